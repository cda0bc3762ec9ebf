"""Rerun recorder: streams a run into a rerun ``.rrd`` file while it goes, or writes a
finished :class:`~mjquad.io.result.Result` (:func:`write_rrd`, which replays it).

The file sink is opened first, then each block of samples is sent with ``send_columns`` as it
comes (:meth:`Recorder.write`), so the recording never waits for the end of the run and never
holds it in memory. Poses and time series are logged every ``stride``-th control step (the
recording rate); motor stops/restarts, leader changes and events at their exact times. The
default blueprint (:mod:`mjquad.io.blueprint`), which frames the area flown, is written when
the file is closed. Everything is on one duration timeline, ``sim_time`` (s). World frame,
z up, metres.

Entity layout:
    ``run``: static Markdown summary of the run (scenario, controller, seed, status).
    ``world/obstacles/{k}``: static ``Boxes3D`` or ``Cylinders3D``.
    ``world/drones/{i}``: ``Transform3D`` over time (body pose, p_W and q_WB).
    ``world/drones/{i}/arms``, ``world/drones/{i}/rotors``: static drone shape in the body frame;
    its colour turns grey while the drone is inactive (motors off).
    ``world/drones/{i}/marker``: a point of fixed screen size on the drone, labelled with its
    index (and ``leader``), so that it shows at any zoom; grey while inactive.
    ``world/team``: ``Transform3D`` of the centroid of the running drones (the 3-D eye
    follows it).
    ``world/trails/{i}``: ``LineStrips3D`` of the path flown so far (sub-sampled).
    ``world/references/{i}``: ``Points3D`` of the position reference p_ref_W.
    ``world/slots``: ``Points3D`` of the ideal formation slots (sub-sampled).
    ``world/links``: ``LineStrips3D`` from the leader to each running follower (sub-sampled).
    ``world/sensed``: ray hits of the obstacle sensors, at the time of each scan.
    ``world/safety_zone``: the leader's safety zone ring (sub-sampled).
    ``world/manoeuvres/{k}``: each planned half-circle rescue manoeuvre (final plan).
    ``world/wind``: wind arrows at the drones (when any wind).
    ``plots/...``: the time series of :mod:`mjquad.io.series` (first
    :data:`MAX_PLOTTED_DRONES` drones only, to keep files small), and
    ``plots/separation_m``, the smallest distance between two running drones.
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

from mjquad.io import overlays, scene, series
from mjquad.io.accumulate import separation_per_sample
from mjquad.io.blueprint import Layout, blueprint, footprint
from mjquad.io.result import Result, Trajectory
from mjquad.io.scene import INACTIVE_RGB, TIMELINE, WARN_KINDS, drone_rgb, time_column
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
        self.rec.save(self.path)  # the blueprint is written when the file is closed
        self.prev_active: np.ndarray | None = None
        self.prev_leader = -1
        self.team_start: np.ndarray | None = None  # team centroid at the first sample, m
        self.styled = False  # series styles logged (at the first sample: names need roles)
        self.estimates = False  # measured / estimated series on (once they differ)
        self.prev_ref = np.full((n, 3), np.nan)
        self.trails = overlays.Trails(n)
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
            scene.log_static(self.rec, n, self.obstacles, zone=bool(self.zone), wind=wind)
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
        t = np.asarray(block.t_s, dtype=np.float64)
        steps = step0 + np.arange(k)
        rows = np.flatnonzero(steps % self.stride == 0)
        p_all, active = np.asarray(block.p_W, dtype=np.float64), np.asarray(block.active, bool)
        finite = np.isfinite(p_all).all(axis=2)
        if finite.any():
            xy = p_all[finite][:, :2]
            self.lo, self.hi = np.minimum(self.lo, xy.min(0)), np.maximum(self.hi, xy.max(0))
        if self.team_start is None:
            c, ok = overlays.team_centroid(p_all[:1], active[:1])
            self.team_start = c[0] if ok[0] else np.zeros(3)
        self._styles(block, rows)
        self._activity(t, active, np.asarray(block.leader, dtype=int))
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
                "ok": finite[rows] & np.isfinite(q_xyzw).all(axis=2), "active": active[rows],
                "sep": np.where(np.isfinite(sep), sep, np.nan),
                "series": series.values(block, rows, formation_error_m, wind=self.wind,
                                        plotted=MAX_PLOTTED_DRONES,
                                        estimates=self.estimates)})
            self.pending_rows += len(rows)
        trail_rows = np.flatnonzero(steps % self.trail_stride == 0)
        self.trails.add(t[trail_rows], p_all[trail_rows], finite[trail_rows])
        if len(trail_rows):
            self.last_trail_step = int(steps[trail_rows[-1]])
        self.last = (int(steps[-1]), float(t[-1]), p_all[-1].copy())
        over = np.flatnonzero(steps % self.overlay_stride == 0)
        if len(over):
            self.pending_overlays.append(overlays.rows_of(block, over))
        if self.pending_rows >= self.chunk_rows:
            self._emit()

    def _styles(self, block: Trajectory, rows: np.ndarray) -> None:
        """Logs the series' names and colours at the first sample (the legend names the
        leader), and the measured / estimated ones once they first differ from the truth."""
        leader = int(block.leader[0])
        if not self.styled:
            self.styled = True
            scene.log_series_styles(self.rec, series.styles(
                self.n, MAX_PLOTTED_DRONES, leader, wind=self.wind))
        if not self.estimates and series.estimates_differ(block, rows):
            self.estimates = True
            scene.log_series_styles(self.rec, [
                s for i in range(min(self.n, MAX_PLOTTED_DRONES))
                for s in series.estimate_styles(i, leader)])

    def _emit(self) -> None:
        """Sends the buffered recorded rows: one chunk per entity and window, so the file's
        chunk index (kept in memory until the footer is written) grows slowly."""
        self.trails.emit(self.rec)
        self._emit_overlays()
        self._emit_sensed()
        if not self.pending:
            return
        rec, n = self.rec, self.n
        pieces, self.pending, self.pending_rows = self.pending, [], 0
        cat = {k: np.concatenate([piece[k] for piece in pieces])
               for k in ("t", "p", "q", "ref", "moved", "ok", "sep", "active")}
        t, p, q, ok, ref, moved = (cat[k] for k in ("t", "p", "q", "ok", "ref", "moved"))
        ii, jj = np.nonzero(ok.T)  # one chunk per drone: its rows, drone after drone
        scene.send_split(rec, [f"world/drones/{i}" for i in range(n)], ok.sum(axis=0), t[jj],
                         rr.Transform3D.columns(translation=p[jj, ii], quaternion=q[jj, ii]))
        ii, jj = np.nonzero(moved.T)
        scene.send_split(rec, [f"world/references/{i}" for i in range(n)],
                         moved.sum(axis=0), t[jj], rr.Points3D.columns(positions=ref[jj, ii]))
        overlays.emit_team(rec, t, p, cat["active"])
        paths, times, values = [], [], []
        names = dict.fromkeys(name for piece in pieces for name in piece["series"])
        for name in names:  # a series that starts late (the estimates) has fewer rows
            have = [piece for piece in pieces if name in piece["series"]]
            paths.append(f"plots/{name}")
            times += [h["t"] for h in have]
            values.append(np.concatenate([h["series"][name] for h in have]))
        if n >= 2:
            paths.append("plots/separation_m")
            times.append(t)
            values.append(cat["sep"])
        scene.send_split(rec, paths, [len(v) for v in values], np.concatenate(times),
                         rr.Scalars.columns(scalars=np.concatenate(values)))

    def _activity(self, t: np.ndarray, active: np.ndarray, leader: np.ndarray) -> None:
        """Colours, labels and event rows at every motor stop / restart and leader change
        (exact, full rate)."""
        first = self.prev_active is None
        prev = active[0] if first else self.prev_active
        flips = np.concatenate([prev[None], active[:-1]]) != active  # (k, N)
        lead_flips = np.concatenate([[self.prev_leader], leader[:-1]]) != leader
        self.prev_active, self.prev_leader = active[-1].copy(), int(leader[-1])
        if not (first or flips.any() or lead_flips.any()):
            return  # the common case: nothing changed
        rows = []  # (drone, time, text) of the events, drone after drone, in time order
        if first:
            rows += [(i, float(t[0]), "inactive at start") for i in np.flatnonzero(~active[0])]
        ii, jj = np.nonzero(flips.T)
        rows += [(i, float(t[j]), "motors " + ("restarted (active)" if active[j, i]
                                                else "stopped (inactive)"))
                 for i, j in zip(ii.tolist(), jj.tolist(), strict=True)]
        rows.sort(key=lambda r: r[0])  # stable: each drone's rows stay in time order
        self.event_rows += [(tk, "WARN", f"[inactive] drone {i}: {text}") for i, tk, text in rows]
        if first:
            flips[0] = True  # every drone's colour at the start
        ii, jj = np.nonzero(flips.T)
        rgb = np.array([drone_rgb(i) for i in range(self.n)], dtype=np.uint8)
        colors = np.where(active[jj, ii][:, None], rgb[ii], INACTIVE_RGB).astype(np.uint8)
        counts = flips.sum(axis=0)
        for part, archetype in (("arms", rr.Boxes3D), ("rotors", rr.Ellipsoids3D)):
            scene.send_split(self.rec, [f"world/drones/{i}/{part}" for i in range(self.n)],
                             counts, t[jj], archetype.columns(colors=colors))
        marks = np.flatnonzero(flips.any(axis=1) | lead_flips)
        if len(marks):
            colors = np.where(active[marks][:, :, None], rgb[None], INACTIVE_RGB)
            scene.log_labels(self.rec, t[marks], leader[marks], self.n, colors)

    def _emit_overlays(self) -> None:
        if not self.pending_overlays:
            return
        o = {k: np.concatenate([piece[k] for piece in self.pending_overlays])
             for k in self.pending_overlays[0]}
        self.pending_overlays = []
        overlays.emit(self.rec, o, zone_radius_m=self.zone, wind=self.wind)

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
        """Logs the final trail points, summary, manoeuvres and events; closes the file
        (blueprint and footer written)."""
        try:
            if self.last is not None and self.last[0] != self.last_trail_step:
                step, t_last, p_last = self.last
                self.trails.add(np.array([t_last]), p_last[None],
                                np.isfinite(p_last).all(axis=1)[None])
            self._emit()
            scene.log_summary(self.rec, result)
            scene.log_events(self.rec, result, self.event_rows)
            self.rec.flush()
        finally:
            self.abort()

    def layout(self) -> Layout:
        """The blueprint's layout: the map frames the area flown and the obstacles."""
        start = self.team_start if self.team_start is not None else np.zeros(3)
        lo, hi = footprint(self.lo, self.hi, self.obstacles, margin_m=max(self.zone, 2.0))
        return Layout(n_drones=self.n, lo_xy_m=lo, hi_xy_m=hi,
                      team_p_W=tuple(map(float, start)),
                      duration_s=self.last[1] if self.last is not None else 1.0,
                      wind=self.wind, estimates=self.estimates)

    def abort(self) -> None:
        """Sends what is buffered and the blueprint (best effort) and closes the file sink,
        writing the footer; what was sent stays readable."""
        try:
            with contextlib.suppress(Exception):
                self._emit()
            with contextlib.suppress(Exception):
                self.rec.send_blueprint(blueprint(self.layout()), make_active=True,
                                        make_default=True)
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
