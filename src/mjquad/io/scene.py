"""The static and end-of-run parts of a recording: blueprint, arena, drone shapes, run
summary, floor, manoeuvres and the event log (used by :mod:`mjquad.io.recording`)."""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mjquad.io.result import Result, Trajectory
from mjquad.state import Obstacle

#: Name of the (duration) timeline, in seconds of simulated time.
TIMELINE = "sim_time"
#: Event kinds logged at WARN level; every other kind is INFO.
WARN_KINDS = frozenset({"collision", "crash", "crashed", "diverged", "interrupted"})

#: Drone shape in the body frame: arm length, arm cross-section, rotor radius, m.
ARM_LENGTH_M = 0.46
ARM_SECTION_M = 0.02
ROTOR_RADIUS_M = 0.15
ROTOR_CENTERS_B = np.array(
    [[0.23, 0.0, 0.058], [-0.23, 0.0, 0.058], [0.0, 0.23, 0.058], [0.0, -0.23, 0.058]]
)

_TAB10_HEX = "1f77b4ff7f0e2ca02cd627289467bd8c564be377c27f7f7fbcbd2217becf"  # matplotlib tab10
PALETTE = np.frombuffer(bytes.fromhex(_TAB10_HEX), dtype=np.uint8).reshape(-1, 3)
AXIS_RGB = np.array([[220, 50, 50], [50, 170, 50], [50, 90, 220]], dtype=np.uint8)
REF_RGB = (0.5 * AXIS_RGB + 127).astype(np.uint8)  # paler shades of the axis colours
INACTIVE_RGB = np.array([90, 90, 90], dtype=np.uint8)
OBSTACLE_RGBA = (150, 110, 80, 255)
SOLID = rr.components.FillMode.Solid


def time_column(t_s: np.ndarray) -> rr.TimeColumn:
    """The ``sim_time`` column of sample times t_s (s)."""
    return rr.TimeColumn(TIMELINE, duration=np.asarray(t_s, dtype=np.float64))


def drone_rgb(i: int) -> np.ndarray:
    """Drone i's colour."""
    return PALETTE[i % len(PALETTE)]


def blueprint() -> rrb.Blueprint:
    """The default layout: 3D arena, time-series tabs and the event log."""
    plots = rrb.Tabs(
        rrb.TimeSeriesView(origin="plots", contents=["$origin/position/**",
                                                     "$origin/reference/**"],
                           name="position / reference [m]"),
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


def obstacle_archetype(obstacle: Obstacle) -> rr.Boxes3D | rr.Cylinders3D:
    """A box or cylinder obstacle as a rerun archetype.

    Raises:
        ValueError: for an unknown shape.
    """
    center = [list(map(float, obstacle.center_m))]
    if obstacle.shape == "box":
        half = [[0.5 * float(s) for s in obstacle.size_m]]
        return rr.Boxes3D(centers=center, half_sizes=half, colors=[OBSTACLE_RGBA],
                          fill_mode=SOLID)
    if obstacle.shape == "cylinder":
        radius, height = (float(s) for s in obstacle.size_m)
        return rr.Cylinders3D(centers=center, radii=[radius], lengths=[height],
                              colors=[OBSTACLE_RGBA], fill_mode=SOLID)
    raise ValueError(f"unknown obstacle shape {obstacle.shape!r}")


def log_static(rec: rr.RecordingStream, n: int, obstacles: tuple[Obstacle, ...],
               series: list[tuple[str, np.ndarray]], *, zone: bool, wind: bool) -> None:
    """Logs what does not change: axes, obstacles, drone shapes and every entity's style.

    Args:
        rec: The recording.
        n: Team size N.
        obstacles: The arena's obstacles.
        series: (name under ``plots/``, colour) of every time series.
        zone: Whether the safety zone ring is logged.
        wind: Whether wind arrows are logged.
    """
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for k, obstacle in enumerate(obstacles):
        rec.log(f"world/obstacles/{k}", obstacle_archetype(obstacle), static=True)
    half_arm, half_sec = 0.5 * ARM_LENGTH_M, 0.5 * ARM_SECTION_M
    arms = rr.Boxes3D.from_fields(
        half_sizes=[[half_arm, half_sec, half_sec], [half_sec, half_arm, half_sec]],
        fill_mode=SOLID)
    rotors = rr.Ellipsoids3D.from_fields(
        half_sizes=np.tile([ROTOR_RADIUS_M, ROTOR_RADIUS_M, 0.005], (4, 1)),
        centers=ROTOR_CENTERS_B)
    for i in range(n):
        rgb = drone_rgb(i)
        rec.log(f"world/drones/{i}/arms", arms, static=True)
        rec.log(f"world/drones/{i}/rotors", rotors, static=True)
        rec.log(f"world/trails/{i}", rr.LineStrips3D.from_fields(colors=[rgb], radii=[0.01]),
                static=True)
        rec.log(f"world/references/{i}", rr.Points3D.from_fields(colors=[rgb], radii=[0.04]),
                static=True)
    for name, rgb in series:
        rec.log(f"plots/{name}", rr.SeriesLines(names=name, colors=[rgb]), static=True)
    if n >= 2:
        rec.log("world/slots", rr.Points3D.from_fields(radii=0.25, colors=[[255, 255, 255]]),
                static=True)
        rec.log("world/links", rr.LineStrips3D.from_fields(radii=0.03, colors=[[120, 200, 255]]),
                static=True)
        rec.log("plots/separation_m", rr.SeriesLines(names="min separation"), static=True)
    if zone:
        rec.log("world/safety_zone", rr.LineStrips3D.from_fields(radii=0.05,
                                                                 colors=[[255, 120, 0]]),
                static=True)
    if wind:
        rec.log("world/wind", rr.Arrows3D.from_fields(colors=[[90, 160, 255]], radii=0.04),
                static=True)
    rec.log("world/sensed", rr.Points3D.from_fields(radii=0.15, colors=[[255, 200, 0]]),
            static=True)


def log_summary(rec: rr.RecordingStream, result: Result, lo: np.ndarray,
                hi: np.ndarray) -> None:
    """Logs the run's Markdown summary, the floor under the xy extent [lo, hi] flown (and the
    obstacles) and each planned half-circle manoeuvre."""
    lines = [
        f"# {result.scenario}",
        f"- controller: `{result.controller}`",
        f"- seed: {result.seed}",
        f"- status: **{result.status}** {result.message}",
        f"- simulated time: {result.sim_time_s:.3f} s, wall time: {result.wall_time_s:.3f} s",
        f"- roles: {', '.join(result.roles)}",
    ]
    lines += [f"- {k}: {v}" for k, v in sorted(result.metrics.items()) if np.isscalar(v)]
    rec.log("run", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN),
            static=True)
    xy = [np.array([lo, hi])] if np.isfinite(lo).all() and np.isfinite(hi).all() else []
    xy += [np.atleast_2d(np.asarray(o.center_m, dtype=float)[:2]) for o in result.obstacles]
    xy_all = np.concatenate(xy) if xy else np.zeros((1, 2))
    lo, hi = xy_all.min(axis=0) - 1.0, xy_all.max(axis=0) + 1.0
    rec.log("world/floor", rr.Boxes3D(centers=[[*(0.5 * (lo + hi)), -0.01]],
                                      half_sizes=[[*(0.5 * (hi - lo)), 0.01]],
                                      colors=[(200, 200, 200, 255)], fill_mode=SOLID),
            static=True)
    tr = result.trajectory
    z = float(np.median(tr.p_ref_W[:, 0, 2])) if len(tr.t_s) else 0.0
    for k, det in enumerate(result.detours):
        c, r, side = np.asarray(det["center_m"]), det["radius_m"], det["side"]
        d = np.asarray(det.get("direction", [1.0, 0.0]))
        nrm = np.array([-d[1], d[0]])
        th = np.linspace(det["theta_start"], det["theta_end"], 60)
        arc = c + r * (-np.cos(th)[:, None] * d + side * np.sin(th)[:, None] * nrm)
        rec.log(f"world/manoeuvres/{k}",
                rr.LineStrips3D([np.column_stack([arc, np.full(len(arc), z)])], radii=0.1,
                                colors=[[255, 60, 160]]), static=True)


def log_events(rec: rr.RecordingStream, result: Result,
               extra: list[tuple[float, str, str]]) -> None:
    """Logs the run's events and the ``extra`` (t_s, level, text) rows, in time order."""
    rows = list(extra)
    for e in result.events:
        who = "team" if e.drone is None else f"drone {e.drone}"
        level = "WARN" if e.kind in WARN_KINDS else "INFO"
        rows.append((float(e.t_s), level, f"[{e.kind}] {who}: {e.message}"))
    if result.status == "interrupted":
        rows.append((result.sim_time_s, "WARN", f"[interrupted] team: {result.message}"))
    if not rows:
        return
    rows.sort(key=lambda row: row[0])
    rec.send_columns("events", indexes=[time_column(np.array([r[0] for r in rows]))],
                     columns=rr.TextLog.columns(text=[r[2] for r in rows],
                                                level=[r[1] for r in rows]))


def series_styles(n: int, wind: bool, plotted: int) -> list[tuple[str, np.ndarray]]:
    """(name under ``plots/``, colour) of every time series, for the first ``plotted`` drones
    of a team of ``n`` (wind and drag series only with ``wind``)."""
    out = []
    for i in range(min(n, plotted)):
        out += [(f"position/{i}/{a}", AXIS_RGB[k]) for k, a in enumerate("xyz")]
        out += [(f"reference/{i}/{a}", REF_RGB[k]) for k, a in enumerate("xyz")]
        out += [(f"rotor_speed_rpm/{i}/{r + 1}", PALETTE[r]) for r in range(4)]
        out.append((f"altitude_measured/{i}", drone_rgb(i)))
        if n >= 2:
            out.append((f"formation_error_m/{i}", drone_rgb(i)))
        if wind:
            out += [(f"{q}/{i}/{a}", AXIS_RGB[k]) for q in ("wind_mps", "drag_force_n")
                    for k, a in enumerate("xyz")]
    return out


def series_values(block: Trajectory, rows: np.ndarray, form: np.ndarray, wind: bool,
                  plotted: int) -> dict[str, np.ndarray]:
    """The values of :func:`series_styles`' series at the block's ``rows`` (copies).

    Args:
        block: k samples.
        rows: The recorded rows of the block.
        form: Formation error of each drone per sample, (k, N) m.
        wind: Include wind and drag.
        plotted: How many drones have series.
    """
    n = block.p_W.shape[1]
    out = {}
    for i in range(min(n, plotted)):
        for k, a in enumerate("xyz"):
            out[f"position/{i}/{a}"] = block.p_W[rows, i, k]
            out[f"reference/{i}/{a}"] = block.p_ref_W[rows, i, k]
            if wind:
                out[f"wind_mps/{i}/{a}"] = block.wind_W[rows, i, k]
                out[f"drag_force_n/{i}/{a}"] = block.drag_W[rows, i, k]
        for r in range(4):
            out[f"rotor_speed_rpm/{i}/{r + 1}"] = block.rotor_speed_rpm[rows, i, r]
        out[f"altitude_measured/{i}"] = block.z_meas_m[rows, i]
        if n >= 2:
            out[f"formation_error_m/{i}"] = form[rows, i]
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}
