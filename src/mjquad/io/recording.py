"""Rerun recorder: streams a run into a rerun ``.rrd`` file while it goes, or writes a
finished :class:`~mjquad.io.result.Result` (:func:`write_rrd`, which replays it).

The file sink is opened first (with the default blueprint), then each block of samples is sent
with ``send_columns`` as it comes (:meth:`Recorder.write`), so the recording never waits for
the end of the run and never holds it in memory. Poses and time series are logged every
``stride``-th control step (the recording rate); motor stops/restarts and events at their exact
times. Everything is on one duration timeline, ``sim_time`` (s). World frame, z up, metres.

Entity layout:
    ``run``: static Markdown summary of the run (scenario, controller, seed, status).
    ``world/floor``: static thin box under the arena.
    ``world/obstacles/{k}``: static ``Boxes3D`` or ``Cylinders3D``.
    ``world/drones/{i}``: ``Transform3D`` over time (body pose, p_W and q_WB).
    ``world/drones/{i}/arms``, ``world/drones/{i}/rotors``: static drone shape in the body frame;
    its colour turns grey while the drone is inactive (motors off).
    ``world/trails/{i}``: ``LineStrips3D`` of the path flown so far (sub-sampled).
    ``world/references/{i}``: ``Points3D`` of the position reference p_ref_W.
    ``world/slots``: ``Points3D`` of the ideal formation slots (sub-sampled).
    ``world/links``: ``LineStrips3D`` from the leader to each running follower (sub-sampled).
    ``plots/separation_m``: smallest distance between two running drones.
    ``plots/formation_error_m/{i}``: distance of each drone from its ideal slot.
    ``world/sensed``: ray hits of the obstacle sensors, at the time of each scan.
    ``world/safety_zone``: the leader's safety zone ring (sub-sampled).
    ``world/manoeuvres/{k}``: each planned half-circle rescue manoeuvre (final plan).
    ``world/wind``, ``plots/wind_mps/{i}/*``, ``plots/drag_force_n/{i}/*``: wind (when any).
    ``plots/...`` (first :data:`MAX_PLOTTED_DRONES` drones only, to keep files small):
    ``plots/position/{i}/{x,y,z}``, ``plots/reference/{i}/{x,y,z}``: ``Scalars``, m.
    ``plots/rotor_speed_rpm/{i}/{1..4}``: ``Scalars``, RPM.
    ``plots/altitude_measured/{i}``: ``Scalars``, altitude seen by the controller, m.
    ``events``: ``TextLog`` of the run's events and of drones stopping or restarting.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import pathlib
import uuid

import numpy as np
import rerun as rr

from mjquad.io import scene
from mjquad.io.accumulate import separation_per_sample
from mjquad.io.result import Result, Trajectory
from mjquad.io.scene import (
    INACTIVE_RGB,
    TIMELINE,
    WARN_KINDS,
    drone_rgb,
    time_column,
)
from mjquad.state import Obstacle

__all__ = ["MAX_PLOTTED_DRONES", "TIMELINE", "WARN_KINDS", "Recorder", "recording_id",
           "recording_id_of", "write_rrd"]

#: Time series are logged for the first this-many drones only; poses are logged for all.
MAX_PLOTTED_DRONES = 10
#: A trail has at most about this many vertices (sub-sampled evenly over the planned run).
MAX_TRAIL_POINTS = 100
MAX_LINK_ROWS = 500  # time samples of the slots, links, zone and wind arrows over the run
#: Rows per block when :func:`write_rrd` replays a finished Result.
REPLAY_BLOCK = 1024
#: Recorded rows buffered before they are sent (one chunk per entity per window), and the
#: memory that window may take.
WINDOW_ROWS, WINDOW_BYTES = 2048, 8 * 2**20
SENSED_POINTS_PER_WINDOW = 200_000  # ray hits buffered at most (then sent early)

_NAMESPACE = uuid.UUID("5b0c7e52-8d7e-4c1e-9a57-2f3d6f0b9a11")


def recording_id_of(scenario: str, controller: str, seed: int) -> str:
    """Deterministic recording id (a UUID5 string) of a scenario, controller and seed."""
    return str(uuid.uuid5(_NAMESPACE, f"{scenario}|{controller}|{seed}"))


def recording_id(result: Result) -> str:
    """Deterministic recording id of a run: the same for the same scenario, controller, seed."""
    return recording_id_of(result.scenario, result.controller, result.seed)


class Recorder:
    """Streams a run into a ``.rrd`` file: open, :meth:`write` blocks, :meth:`finish`.

    Args:
        path: Output ``.rrd`` file (parent dirs created).
        n_drones: Team size N.
        control_dt_s: Time between consecutive samples fed to :meth:`write`, s.
        planned_steps: Samples the run will have (sets the trail and overlay sub-sampling).
        recording_id: Rerun recording id.
        name: Recording name shown by the viewer.
        obstacles: The arena's obstacles (logged statically).
        zone_radius_m: Radius of the leader's safety zone ring (0: none).
        rate_hz: Recording rate of poses and time series, Hz; None: every sample.
        wind: Log wind arrows and wind / drag series.
        application_id: Rerun application id.

    Raises:
        RuntimeError: Rerun logging is disabled (e.g. ``RERUN=off`` in the environment).
        ValueError: An obstacle has an unknown shape (the file is closed first).
    """

    def __init__(self, path: str | pathlib.Path, *, n_drones: int, control_dt_s: float,
                 planned_steps: int, recording_id: str, name: str,
                 obstacles: tuple[Obstacle, ...] = (), zone_radius_m: float = 0.0,
                 rate_hz: float | None = None, wind: bool = False,
                 application_id: str = "mjquad") -> None:
        self.path = pathlib.Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.n = n = int(n_drones)
        self.stride = 1 if rate_hz is None else max(1, round(1.0 / (rate_hz * control_dt_s)))
        planned = max(1, int(planned_steps))
        self.trail_stride = max(1, math.ceil(planned / MAX_TRAIL_POINTS))
        self.overlay_stride = max(1, planned // MAX_LINK_ROWS)
        self.obstacles, self.wind = tuple(obstacles), wind
        self.zone = float(zone_radius_m) if obstacles else 0.0
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        if not self.rec.is_enabled():
            raise RuntimeError("rerun logging is disabled; cannot write a recording")
        self.rec.save(self.path, default_blueprint=scene.blueprint())
        self.prev_active: np.ndarray | None = None
        self.prev_ref = np.full((n, 3), np.nan)
        self.trails: list[list[np.ndarray]] = [[] for _ in range(n)]
        self.pending_trails: list[list[tuple[float, np.ndarray]]] = [[] for _ in range(n)]
        self.last_trail_step = -1
        self.last = None  # (step, t, p_W) of the last sample
        self.lo, self.hi = np.full(2, np.inf), np.full(2, -np.inf)
        self.event_rows: list[tuple[float, str, str]] = []
        #: Recorded rows are sent in windows of this many (bounded by WINDOW_BYTES).
        self.chunk_rows = max(16, min(WINDOW_ROWS, WINDOW_BYTES // (8 * 16 * n + 8 * 64)))
        self.pending: list[dict] = []
        self.pending_rows = 0
        self.pending_overlays: list[dict] = []
        self.pending_sensed: list[tuple[float, np.ndarray]] = []
        try:
            self.rec.send_recording_name(name)
            styles = scene.series_styles(n, wind, MAX_PLOTTED_DRONES)
            scene.log_static(self.rec, n, self.obstacles, styles, zone=bool(self.zone),
                             wind=wind)
        except Exception:
            self.abort()
            raise

    # ----------------------------------------------------------------------------- streamed

    def write(self, block: Trajectory, step0: int, separation_m: np.ndarray,
              formation_error_m: np.ndarray) -> None:
        """Sends a block of samples whose first row is sample ``step0`` (0-based).

        Args:
            block: k consecutive samples.
            step0: Index of the block's first sample in the run.
            separation_m: Smallest distance between running drones per sample, (k,) m.
            formation_error_m: Distance of each drone from its slot per sample, (k, N) m.
        """
        k = len(block.t_s)
        if k == 0:
            return
        n = self.n
        t = np.asarray(block.t_s, dtype=np.float64)
        steps = step0 + np.arange(k)
        rows = np.flatnonzero(steps % self.stride == 0)
        p_all, active = np.asarray(block.p_W, dtype=np.float64), np.asarray(block.active, bool)
        finite = np.isfinite(p_all).all(axis=2)
        if finite.any():
            xy = p_all[finite][:, :2]
            self.lo, self.hi = np.minimum(self.lo, xy.min(0)), np.maximum(self.hi, xy.max(0))
        self._activity(t, active)
        p_ref = np.asarray(block.p_ref_W, dtype=np.float64)[rows]
        moved = np.isfinite(p_ref).all(axis=2)
        prev = np.concatenate([self.prev_ref[None], p_ref[:-1]])
        moved &= np.any(p_ref != prev, axis=2)  # only when the reference moves
        q_xyzw = np.asarray(block.q_WB, np.float64)[rows][:, :, [1, 2, 3, 0]]  # MuJoCo: wxyz
        if len(rows):
            self.prev_ref = p_ref[-1].copy()
            sep = separation_m[rows]
            self.pending.append({
                "t": t[rows], "p": p_all[rows], "q": q_xyzw, "ref": p_ref, "moved": moved,
                "ok": finite[rows] & np.isfinite(q_xyzw).all(axis=2),
                "sep": np.where(np.isfinite(sep), sep, np.nan),
                "series": scene.series_values(block, rows, formation_error_m, self.wind,
                                              MAX_PLOTTED_DRONES)})
            self.pending_rows += len(rows)
        trail_rows = np.flatnonzero(steps % self.trail_stride == 0)
        for i in range(n):
            self._trail(i, t[trail_rows], p_all[trail_rows, i], finite[trail_rows, i])
        if len(trail_rows):
            self.last_trail_step = int(steps[trail_rows[-1]])
        self.last = (int(steps[-1]), float(t[-1]), p_all[-1].copy())
        self._overlays(block, np.flatnonzero(steps % self.overlay_stride == 0))
        if self.pending_rows >= self.chunk_rows:
            self._emit()

    def _emit(self) -> None:
        """Sends the buffered recorded rows: one chunk per entity and window, so the file's
        chunk index (kept in memory until the footer is written) grows slowly."""
        self._emit_trails()
        self._emit_overlays()
        self._emit_sensed()
        if not self.pending:
            return
        rec, n = self.rec, self.n
        cat = {k: np.concatenate([piece[k] for piece in self.pending])
               for k in ("t", "p", "q", "ref", "moved", "ok", "sep")}
        series = {name: np.concatenate([piece["series"][name] for piece in self.pending])
                  for name in self.pending[0]["series"]}
        self.pending, self.pending_rows = [], 0
        t, p, q, ok, ref, moved = (cat[k] for k in ("t", "p", "q", "ok", "ref", "moved"))
        for i in range(n):
            good, mv = ok[:, i], moved[:, i]
            if good.any():
                rec.send_columns(f"world/drones/{i}", indexes=[time_column(t[good])],
                                 columns=rr.Transform3D.columns(translation=p[good, i],
                                                                quaternion=q[good, i]))
            if mv.any():
                rec.send_columns(f"world/references/{i}", indexes=[time_column(t[mv])],
                                 columns=rr.Points3D.columns(positions=ref[mv, i]))
        when = [time_column(t)]
        for name, values in series.items():
            rec.send_columns(f"plots/{name}", indexes=when,
                             columns=rr.Scalars.columns(scalars=values))
        if n >= 2:
            rec.send_columns("plots/separation_m", indexes=when,
                             columns=rr.Scalars.columns(scalars=cat["sep"]))

    def _activity(self, t: np.ndarray, active: np.ndarray) -> None:
        """Colours and event rows at every motor stop / restart (exact, full rate)."""
        first = self.prev_active is None
        prev = active[0] if first else self.prev_active
        seq = np.concatenate([prev[None], active])
        for i in range(self.n):
            change = list(np.flatnonzero(seq[1:, i] != seq[:-1, i]))
            if first:
                change = [0, *change]
                if not active[0, i]:
                    self.event_rows.append((float(t[0]), "WARN",
                                            f"[inactive] drone {i}: inactive at start"))
            for j in change if not first else change[1:]:
                state = "restarted (active)" if active[j, i] else "stopped (inactive)"
                self.event_rows.append((float(t[j]), "WARN",
                                        f"[inactive] drone {i}: motors {state}"))
            if change:
                colors = np.where(active[change, i, None], drone_rgb(i),
                                  INACTIVE_RGB).astype(np.uint8)
                when = [time_column(t[change])]
                self.rec.send_columns(f"world/drones/{i}/arms", when,
                                      rr.Boxes3D.columns(colors=colors))
                self.rec.send_columns(f"world/drones/{i}/rotors", when,
                                      rr.Ellipsoids3D.columns(colors=colors))
        self.prev_active = active[-1].copy()

    def _trail(self, i: int, t: np.ndarray, p: np.ndarray, ok: np.ndarray) -> None:
        """Adds trail vertices; each is sent (with the window) as the whole strip so far."""
        for tk, pk in zip(t[ok], p[ok], strict=True):
            self.trails[i].append(pk)
            self.pending_trails[i].append((float(tk), np.array(self.trails[i])))

    def _emit_trails(self) -> None:
        for i, pending in enumerate(self.pending_trails):
            if not pending:
                continue
            strips = [s for _, s in pending]  # one strip: numpy's fast path
            self.rec.send_columns(f"world/trails/{i}",
                                  indexes=[time_column(np.array([t for t, _ in pending]))],
                                  columns=rr.LineStrips3D.columns(
                                      strips=strips[0][None] if len(strips) == 1 else strips))
            pending.clear()

    def _overlays(self, block: Trajectory, rows: np.ndarray) -> None:
        """Buffers the sub-sampled rows of the slots, links, safety zone and wind arrows."""
        if len(rows):
            self.pending_overlays.append({
                "t": block.t_s[rows], "p": block.p_W[rows], "slot": block.slot_W[rows],
                "lead": np.asarray(block.leader[rows], dtype=int),
                "active": np.asarray(block.active[rows], dtype=bool), "wind": block.wind_W[rows]})

    def _emit_overlays(self) -> None:
        if not self.pending_overlays:
            return
        rec, n = self.rec, self.n
        o = {k: np.concatenate([piece[k] for piece in self.pending_overlays])
             for k in self.pending_overlays[0]}
        self.pending_overlays = []
        r = len(o["t"])
        t = [time_column(o["t"])]
        if n >= 2:
            rec.send_columns("world/slots", indexes=t, columns=rr.Points3D.columns(
                positions=o["slot"].reshape(-1, 3)).partition([n] * r))
            lead = o["lead"]
            mate = o["active"] & (np.arange(n)[None] != lead[:, None])  # running followers
            pk, jk = np.nonzero(mate)
            segs = np.stack([o["p"][pk, lead[pk]], o["p"][pk, jk]], axis=1)
            rec.send_columns("world/links", indexes=t, columns=rr.LineStrips3D.columns(
                strips=segs.reshape(-1, 2, 3)).partition(mate.sum(axis=1).tolist()))
        if self.zone:
            ang = np.linspace(0.0, 2.0 * np.pi, 49)
            ring = np.column_stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)]) * self.zone
            lead_p = o["p"][np.arange(r), o["lead"]]
            rec.send_columns("world/safety_zone", indexes=t, columns=rr.LineStrips3D.columns(
                strips=ring[None] + lead_p[:, None]))
        if self.wind:
            rec.send_columns("world/wind", indexes=t, columns=rr.Arrows3D.columns(
                origins=o["p"].reshape(-1, 3), vectors=0.5 * o["wind"].reshape(-1, 3))
                .partition([n] * r))

    def sensed(self, hits) -> None:
        """Ray hits: (t_s, (k, 3) points) per scan that hit something (sent with the window)."""
        self.pending_sensed += [(float(t), np.asarray(p, dtype=float).reshape(-1, 3))
                                for t, p in hits]
        if sum(len(p) for _, p in self.pending_sensed) > SENSED_POINTS_PER_WINDOW:
            self._emit_sensed()

    def _emit_sensed(self) -> None:
        hits, self.pending_sensed = self.pending_sensed, []
        if hits:
            self.rec.send_columns(
                "world/sensed", indexes=[time_column(np.array([h[0] for h in hits]))],
                columns=rr.Points3D.columns(positions=np.concatenate([h[1] for h in hits]))
                .partition([len(h[1]) for h in hits]))

    # ------------------------------------------------------------------------------- finish

    def finish(self, result: Result) -> None:
        """Logs the final trail points, floor, summary, manoeuvres and events; closes the
        file (footer written)."""
        try:
            if self.last is not None and self.last[0] != self.last_trail_step:
                step, t_last, p_last = self.last
                for i in range(self.n):
                    ok = np.isfinite(p_last[i]).all()
                    self._trail(i, np.array([t_last]), p_last[i:i + 1], np.array([ok]))
            self._emit()
            scene.log_summary(self.rec, result, self.lo, self.hi)
            scene.log_events(self.rec, result, self.event_rows)
            self.rec.flush()
        finally:
            self.abort()

    def abort(self) -> None:
        """Sends what is buffered (best effort) and closes the file sink, writing the footer;
        what was sent stays readable."""
        try:
            with contextlib.suppress(Exception):
                self._emit()
        finally:
            self.rec.disconnect()


def write_rrd(result: Result, path: str | pathlib.Path, *, rate_hz: float | None = None,
              application_id: str = "mjquad") -> pathlib.Path:
    """Writes a finished run as a rerun recording to `path` and returns the path.

    Replays the Result's trajectory through a :class:`Recorder` in blocks. Poses, trails and
    references are logged for every drone; the time series under ``plots/`` only for the
    first :data:`MAX_PLOTTED_DRONES` (10). The file embeds a default blueprint and is
    complete (footer written, file closed) when this returns.

    Args:
        result: The run to record.
        path: Output ``.rrd`` file (parent dirs created).
        rate_hz: Recording rate of poses and series, Hz; None: every sample.
        application_id: Rerun application id (groups recordings in the viewer).

    Raises:
        RuntimeError: Rerun logging is disabled (e.g. ``RERUN=off`` in the environment).
        ValueError: An obstacle has an unknown shape.
    """
    tr = result.trajectory
    T = len(tr.t_s)
    rec = Recorder(path, n_drones=tr.n_drones,
                   control_dt_s=result.control_timestep_s * result.sample_stride,
                   planned_steps=T, recording_id=recording_id(result),
                   name=f"{result.scenario} {result.controller} seed {result.seed}",
                   obstacles=result.obstacles, zone_radius_m=result.zone_radius_m,
                   rate_hz=rate_hz, wind=bool(T and np.any(tr.wind_W)),
                   application_id=application_id)
    try:
        for a in range(0, T, REPLAY_BLOCK):
            block = Trajectory(**{f.name: getattr(tr, f.name)[a:a + REPLAY_BLOCK]
                                  for f in dataclasses.fields(tr)})
            active = np.asarray(block.active, dtype=bool)
            rec.write(block, a, separation_per_sample(block.p_W, active),
                      np.linalg.norm(block.p_W - block.slot_W, axis=2))
        rec.sensed(result.sensed)
    except Exception:
        rec.abort()
        raise
    rec.finish(result)
    return pathlib.Path(path)
