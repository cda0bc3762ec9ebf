"""Rerun recorder: writes a :class:`~mjquad.io.result.Result` as a rerun ``.rrd`` file.

Everything is logged on one duration timeline, ``sim_time`` (simulation time, s), mostly with
``send_columns`` so that long runs of large teams stay fast. World frame, z up, metres.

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

import math
import pathlib
import uuid

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mjquad.io.result import Result
from mjquad.state import Obstacle

#: Name of the (duration) timeline, in seconds of simulated time.
TIMELINE = "sim_time"
#: Time series are logged for the first this-many drones only; poses are logged for all.
MAX_PLOTTED_DRONES = 10
#: A trail has at most about this many vertices (the trajectory is sub-sampled evenly).
MAX_TRAIL_POINTS = 100
MAX_LINK_ROWS = 500  # time samples of the slots and links (sub-sampled beyond)
#: Event kinds logged at WARN level; every other kind is INFO.
WARN_KINDS = frozenset({"collision", "crash", "crashed", "diverged"})

#: Drone shape in the body frame: arm length, arm cross-section, rotor radius, m.
ARM_LENGTH_M = 0.46
ARM_SECTION_M = 0.02
ROTOR_RADIUS_M = 0.15
ROTOR_CENTERS_B = np.array(
    [[0.23, 0.0, 0.058], [-0.23, 0.0, 0.058], [0.0, 0.23, 0.058], [0.0, -0.23, 0.058]]
)

_NAMESPACE = uuid.UUID("5b0c7e52-8d7e-4c1e-9a57-2f3d6f0b9a11")
_TAB10_HEX = "1f77b4ff7f0e2ca02cd627289467bd8c564be377c27f7f7fbcbd2217becf"  # matplotlib tab10
_PALETTE = np.frombuffer(bytes.fromhex(_TAB10_HEX), dtype=np.uint8).reshape(-1, 3)
_AXIS_RGB = np.array([[220, 50, 50], [50, 170, 50], [50, 90, 220]], dtype=np.uint8)
_REF_RGB = (0.5 * _AXIS_RGB + 127).astype(np.uint8)  # paler shades of the axis colours
_INACTIVE_RGB = np.array([90, 90, 90], dtype=np.uint8)
_OBSTACLE_RGBA = (150, 110, 80, 255)
_SOLID = rr.components.FillMode.Solid


def recording_id(result: Result) -> str:
    """Deterministic recording id (a UUID5 string) of a run.

    Args:
        result: The run.

    Returns:
        The same id for the same scenario, controller and seed.
    """
    return str(uuid.uuid5(_NAMESPACE, f"{result.scenario}|{result.controller}|{result.seed}"))


def write_rrd(
    result: Result, path: str | pathlib.Path, *, application_id: str = "mjquad"
) -> pathlib.Path:
    """Writes the run as a rerun recording to `path` (parent dirs created) and returns the path.

    Poses, trails and references are logged for every drone. To keep files small, the time
    series under ``plots/`` are logged only for the first :data:`MAX_PLOTTED_DRONES` (10) drones
    of larger teams. The file embeds a default blueprint (3D view of ``world``, time-series tabs
    and the event log) and is complete (footer written, file closed) when this returns.

    Args:
        result: The run to record.
        path: Output ``.rrd`` file.
        application_id: Rerun application id (groups recordings in the viewer).

    Returns:
        `path` as a :class:`pathlib.Path`.

    Raises:
        RuntimeError: Rerun logging is disabled (e.g. ``RERUN=off`` in the environment).
        ValueError: An obstacle has an unknown shape.
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id, recording_id=recording_id(result))
    if not rec.is_enabled():
        raise RuntimeError("rerun logging is disabled; cannot write a recording")
    rec.save(path, default_blueprint=_blueprint())
    try:
        rec.send_recording_name(f"{result.scenario} {result.controller} seed {result.seed}")
        _log_scene(rec, result)
        _log_drones(rec, result)
        _log_plots(rec, result)
        _log_formation(rec, result)
        _log_avoidance(rec, result)
        _log_wind(rec, result)
        _log_events(rec, result)
        rec.flush()
    finally:
        rec.disconnect()  # closes the file sink, writing the footer
    return path


def _time(t_s: np.ndarray) -> rr.TimeColumn:
    return rr.TimeColumn(TIMELINE, duration=np.asarray(t_s, dtype=np.float64))


def _drone_rgb(i: int) -> np.ndarray:
    return _PALETTE[i % len(_PALETTE)]


def _blueprint() -> rrb.Blueprint:
    plots = rrb.Tabs(
        rrb.TimeSeriesView(
            origin="plots",
            contents=["$origin/position/**", "$origin/reference/**"],
            name="position / reference [m]",
        ),
        rrb.TimeSeriesView(origin="plots/rotor_speed_rpm", name="rotor speed [RPM]"),
        rrb.TimeSeriesView(origin="plots/altitude_measured", name="measured altitude [m]"),
        rrb.TimeSeriesView(origin="plots/separation_m", name="min separation [m]"),
        rrb.TimeSeriesView(origin="plots/formation_error_m", name="formation error [m]"),
        rrb.TimeSeriesView(origin="plots/drag_force_n", name="drag force [N]"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="arena"),
            rrb.Vertical(plots, rrb.TextLogView(origin="events", name="events"), row_shares=[3, 1]),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=False,
    )


def _log_scene(rec: rr.RecordingStream, result: Result) -> None:
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    lines = [
        f"# {result.scenario}",
        f"- controller: `{result.controller}`",
        f"- seed: {result.seed}",
        f"- status: **{result.status}** {result.message}",
        f"- simulated time: {result.sim_time_s:.3f} s, wall time: {result.wall_time_s:.3f} s",
        f"- roles: {', '.join(result.roles)}",
    ]
    lines += [f"- {k}: {v}" for k, v in sorted(result.metrics.items()) if np.isscalar(v)]
    rec.log("run", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)

    for k, obstacle in enumerate(result.obstacles):
        rec.log(f"world/obstacles/{k}", _obstacle(obstacle), static=True)

    p = result.trajectory.p_W.reshape(-1, 3)
    xy = [p[np.isfinite(p).all(axis=1), :2]]
    xy += [np.atleast_2d(np.asarray(o.center_m, dtype=float)[:2]) for o in result.obstacles]
    xy_all = np.concatenate(xy) if sum(len(a) for a in xy) else np.zeros((1, 2))
    lo, hi = xy_all.min(axis=0) - 1.0, xy_all.max(axis=0) + 1.0
    rec.log(
        "world/floor",
        rr.Boxes3D(
            centers=[[*(0.5 * (lo + hi)), -0.01]],
            half_sizes=[[*(0.5 * (hi - lo)), 0.01]],
            colors=[(200, 200, 200, 255)],
            fill_mode=_SOLID,
        ),
        static=True,
    )


def _obstacle(obstacle: Obstacle) -> rr.Boxes3D | rr.Cylinders3D:
    center = [list(map(float, obstacle.center_m))]
    if obstacle.shape == "box":
        half = [[0.5 * float(s) for s in obstacle.size_m]]
        return rr.Boxes3D(
            centers=center, half_sizes=half, colors=[_OBSTACLE_RGBA], fill_mode=_SOLID
        )
    if obstacle.shape == "cylinder":
        radius, height = (float(s) for s in obstacle.size_m)
        return rr.Cylinders3D(
            centers=center,
            radii=[radius],
            lengths=[height],
            colors=[_OBSTACLE_RGBA],
            fill_mode=_SOLID,
        )
    raise ValueError(f"unknown obstacle shape {obstacle.shape!r}")


def _log_drones(rec: rr.RecordingStream, result: Result) -> None:
    tr = result.trajectory
    t = np.asarray(tr.t_s, dtype=np.float64)
    n_t = len(t)
    half_arm, half_sec = 0.5 * ARM_LENGTH_M, 0.5 * ARM_SECTION_M
    arms = rr.Boxes3D.from_fields(
        half_sizes=[[half_arm, half_sec, half_sec], [half_sec, half_arm, half_sec]],
        fill_mode=_SOLID,
    )
    rotors = rr.Ellipsoids3D.from_fields(
        half_sizes=np.tile([ROTOR_RADIUS_M, ROTOR_RADIUS_M, 0.005], (4, 1)),
        centers=ROTOR_CENTERS_B,
    )
    stride = max(1, math.ceil(n_t / MAX_TRAIL_POINTS))
    trail_idx = np.unique(np.r_[np.arange(0, n_t, stride), n_t - 1]) if n_t else np.arange(0)
    for i in range(tr.n_drones):
        ent = f"world/drones/{i}"
        rgb = _drone_rgb(i)
        p = np.asarray(tr.p_W[:, i], dtype=np.float64)
        q_xyzw = np.asarray(tr.q_WB[:, i], dtype=np.float64)[:, [1, 2, 3, 0]]  # MuJoCo is wxyz
        ok = np.isfinite(p).all(axis=1) & np.isfinite(q_xyzw).all(axis=1)
        rec.send_columns(
            ent,
            indexes=[_time(t[ok])],
            columns=rr.Transform3D.columns(translation=p[ok], quaternion=q_xyzw[ok]),
        )

        # Shape is static; its colour is temporal and changes when the drone stops/restarts.
        rec.log(f"{ent}/arms", arms, static=True)
        rec.log(f"{ent}/rotors", rotors, static=True)
        active = np.asarray(tr.active[:, i], dtype=bool)
        if n_t:
            change = np.r_[0, np.flatnonzero(active[1:] != active[:-1]) + 1]
            colors = np.where(active[change, None], rgb, _INACTIVE_RGB).astype(np.uint8)
            when = [_time(t[change])]
            rec.send_columns(f"{ent}/arms", when, rr.Boxes3D.columns(colors=colors))
            rec.send_columns(f"{ent}/rotors", when, rr.Ellipsoids3D.columns(colors=colors))

        idx = trail_idx[ok[trail_idx]]
        if len(idx):
            sub_p = p[idx]
            rec.log(
                f"world/trails/{i}",
                rr.LineStrips3D.from_fields(colors=[rgb], radii=[0.01]),
                static=True,
            )
            rec.send_columns(
                f"world/trails/{i}",
                indexes=[_time(t[idx])],
                columns=rr.LineStrips3D.columns(strips=[sub_p[: k + 1] for k in range(len(idx))]),
            )

        p_ref = np.asarray(tr.p_ref_W[:, i], dtype=np.float64)
        keep = np.isfinite(p_ref).all(axis=1)
        keep[1:] &= np.any(p_ref[1:] != p_ref[:-1], axis=1)  # only when the reference moves
        rec.log(
            f"world/references/{i}",
            rr.Points3D.from_fields(colors=[rgb], radii=[0.04]),
            static=True,
        )
        rec.send_columns(
            f"world/references/{i}",
            indexes=[_time(t[keep])],
            columns=rr.Points3D.columns(positions=p_ref[keep]),
        )


def _log_plots(rec: rr.RecordingStream, result: Result) -> None:
    tr = result.trajectory
    time = [_time(tr.t_s)]
    for i in range(min(tr.n_drones, MAX_PLOTTED_DRONES)):
        series = [(f"position/{i}/{a}", tr.p_W[:, i, k], _AXIS_RGB[k]) for k, a in enumerate("xyz")]
        series += [
            (f"reference/{i}/{a}", tr.p_ref_W[:, i, k], _REF_RGB[k]) for k, a in enumerate("xyz")
        ]
        series += [
            (f"rotor_speed_rpm/{i}/{r + 1}", tr.rotor_speed_rpm[:, i, r], _PALETTE[r])
            for r in range(4)
        ]
        series.append((f"altitude_measured/{i}", tr.z_meas_m[:, i], _drone_rgb(i)))
        for name, values, rgb in series:
            path = f"plots/{name}"
            rec.log(path, rr.SeriesLines(names=name, colors=[rgb]), static=True)
            scalars = rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64))
            rec.send_columns(path, indexes=time, columns=scalars)


def _log_formation(rec: rr.RecordingStream, result: Result) -> None:
    """Ideal slots, leader-follower links and the team's separation over time."""
    tr = result.trajectory
    T, N = tr.p_W.shape[:2]
    if T == 0 or N < 2:
        return
    t = tr.t_s
    step = max(1, T // MAX_LINK_ROWS)
    rows = np.arange(0, T, step)
    slots = tr.slot_W[rows].reshape(-1, 3)
    rec.log("world/slots", rr.Points3D.from_fields(radii=0.25, colors=[[255, 255, 255]]),
            static=True)
    rec.send_columns("world/slots", indexes=[_time(t[rows])],
                     columns=rr.Points3D.columns(positions=slots).partition([N] * len(rows)))
    strips, lengths = [], []
    for k in rows:
        lead = int(tr.leader[k])
        mates = [j for j in range(N) if j != lead and tr.active[k, j]]
        strips.extend([np.stack([tr.p_W[k, lead], tr.p_W[k, j]]) for j in mates])
        lengths.append(len(mates))
    rec.log("world/links", rr.LineStrips3D.from_fields(radii=0.03, colors=[[120, 200, 255]]),
            static=True)
    rec.send_columns("world/links", indexes=[_time(t[rows])],
                     columns=rr.LineStrips3D.columns(strips=strips).partition(lengths))
    iu = np.triu_indices(N, 1)
    d = np.linalg.norm(tr.p_W[:, :, None] - tr.p_W[:, None], axis=-1)[:, iu[0], iu[1]]
    both = tr.active[:, iu[0]] & tr.active[:, iu[1]]
    sep = np.where(both, d, np.inf).min(axis=1)
    sep = np.where(np.isfinite(sep), sep, np.nan)
    rec.log("plots/separation_m", rr.SeriesLines(names="min separation"), static=True)
    rec.send_columns("plots/separation_m", indexes=[_time(t)],
                     columns=rr.Scalars.columns(scalars=sep))
    form = np.linalg.norm(tr.p_W - tr.slot_W, axis=2)
    for i in range(min(N, MAX_PLOTTED_DRONES)):
        path = f"plots/formation_error_m/{i}"
        rec.log(path, rr.SeriesLines(names=f"drone {i}", colors=[_drone_rgb(i)]), static=True)
        rec.send_columns(path, indexes=[_time(t)],
                         columns=rr.Scalars.columns(scalars=form[:, i]))


def _log_avoidance(rec: rr.RecordingStream, result: Result) -> None:
    """Sensed ray hits, the leader's safety zone and each planned half circle."""
    tr = result.trajectory
    sensed = result.sensed
    if sensed:
        times = np.array([s[0] for s in sensed])
        pts = [np.asarray(s[1], dtype=float) for s in sensed]
        rec.log("world/sensed", rr.Points3D.from_fields(radii=0.15, colors=[[255, 200, 0]]),
                static=True)
        rec.send_columns("world/sensed", indexes=[_time(times)],
                         columns=rr.Points3D.columns(positions=np.concatenate(pts)).partition(
                             [len(p) for p in pts]))
    zone = result.zone_radius_m
    if zone and len(tr.t_s) and result.obstacles:
        rows = np.arange(0, len(tr.t_s), max(1, len(tr.t_s) // MAX_LINK_ROWS))
        ang = np.linspace(0.0, 2.0 * np.pi, 49)
        ring = np.column_stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)]) * zone
        lead_p = tr.p_W[rows, tr.leader[rows]]
        rec.log("world/safety_zone", rr.LineStrips3D.from_fields(radii=0.05,
                                                                 colors=[[255, 120, 0]]),
                static=True)
        rec.send_columns("world/safety_zone", indexes=[_time(tr.t_s[rows])],
                         columns=rr.LineStrips3D.columns(strips=[ring + p for p in lead_p]))
    for k, det in enumerate(result.detours):
        c, r, side = np.asarray(det["center_m"]), det["radius_m"], det["side"]
        d = np.asarray(det.get("direction", [1.0, 0.0]))
        n = np.array([-d[1], d[0]])
        th = np.linspace(det["theta_start"], det["theta_end"], 60)
        arc = c + r * (-np.cos(th)[:, None] * d + side * np.sin(th)[:, None] * n)
        z = float(tr.p_W[0, 0, 2]) if len(tr.t_s) else 0.0
        z = float(np.median(tr.p_ref_W[:, 0, 2])) if len(tr.t_s) else z
        rec.log(f"world/manoeuvres/{k}",
                rr.LineStrips3D([np.column_stack([arc, np.full(len(arc), z)])], radii=0.1,
                                colors=[[255, 60, 160]]), static=True)


def _log_wind(rec: rr.RecordingStream, result: Result) -> None:
    """Wind vectors at the drones and the drag force time series (only when there is wind)."""
    tr = result.trajectory
    if len(tr.t_s) == 0 or not np.any(tr.wind_W):
        return
    T, N = tr.p_W.shape[:2]
    rows = np.arange(0, T, max(1, T // MAX_LINK_ROWS))
    rec.log("world/wind", rr.Arrows3D.from_fields(colors=[[90, 160, 255]], radii=0.04),
            static=True)
    rec.send_columns("world/wind", indexes=[_time(tr.t_s[rows])],
                     columns=rr.Arrows3D.columns(
                         origins=tr.p_W[rows].reshape(-1, 3),
                         vectors=0.5 * tr.wind_W[rows].reshape(-1, 3)).partition(
                             [N] * len(rows)))
    for i in range(min(N, MAX_PLOTTED_DRONES)):
        for k, a in enumerate("xyz"):
            for name, values in ((f"wind_mps/{i}/{a}", tr.wind_W[:, i, k]),
                                 (f"drag_force_n/{i}/{a}", tr.drag_W[:, i, k])):
                path = f"plots/{name}"
                rec.log(path, rr.SeriesLines(names=name, colors=[_AXIS_RGB[k]]), static=True)
                rec.send_columns(path, indexes=[_time(tr.t_s)],
                                 columns=rr.Scalars.columns(scalars=np.asarray(values, float)))


def _log_events(rec: rr.RecordingStream, result: Result) -> None:
    rows: list[tuple[float, str, str]] = []
    for e in result.events:
        who = "team" if e.drone is None else f"drone {e.drone}"
        level = "WARN" if e.kind in WARN_KINDS else "INFO"
        rows.append((float(e.t_s), level, f"[{e.kind}] {who}: {e.message}"))
    tr = result.trajectory
    active = np.asarray(tr.active, dtype=bool)
    for i in range(tr.n_drones):
        for j in np.flatnonzero(active[1:, i] != active[:-1, i]) + 1:
            state = "restarted (active)" if active[j, i] else "stopped (inactive)"
            rows.append((float(tr.t_s[j]), "WARN", f"[inactive] drone {i}: motors {state}"))
        if len(active) and not active[0, i]:
            rows.append((float(tr.t_s[0]), "WARN", f"[inactive] drone {i}: inactive at start"))
    if not rows:
        return
    rows.sort(key=lambda row: row[0])
    rec.send_columns(
        "events",
        indexes=[_time(np.array([row[0] for row in rows]))],
        columns=rr.TextLog.columns(text=[row[2] for row in rows], level=[row[1] for row in rows]),
    )
