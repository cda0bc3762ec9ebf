"""The static and end-of-run parts of a recording: arena, drone shapes and markers, entity
styles, run summary, manoeuvres and the event log (used by :mod:`mjquad.io.recording`).

Lines and markers that must show at the mission's scale (hundreds of metres) are sized in
screen units (``rr.Radius.ui_points``): trails, links, the safety zone, the manoeuvres and a
labelled marker on every drone, so the team is visible at any zoom.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun_bindings

from mjquad.io import series
from mjquad.io.blueprint import TIMELINE
from mjquad.io.result import Result
from mjquad.io.series import drone_rgb
from mjquad.state import Obstacle

__all__ = ["INACTIVE_RGB", "TIMELINE", "WARN_KINDS", "detour_arc", "drone_rgb", "log_events",
           "log_series_styles", "log_static", "log_summary", "send_split", "time_column"]

#: Event kinds logged at WARN level; every other kind is INFO.
WARN_KINDS = frozenset({"collision", "crash", "crashed", "diverged", "interrupted"})

#: Drone shape in the body frame: arm length, arm cross-section, rotor radius, m.
ARM_LENGTH_M = 0.46
ARM_SECTION_M = 0.02
ROTOR_RADIUS_M = 0.15
ROTOR_CENTERS_B = np.array(
    [[0.23, 0.0, 0.058], [-0.23, 0.0, 0.058], [0.0, 0.23, 0.058], [0.0, -0.23, 0.058]]
)
INACTIVE_RGB = np.array([90, 90, 90], dtype=np.uint8)
OBSTACLE_RGBA = (150, 110, 80, 255)
ZONE_RGB, LINK_RGB, MANOEUVRE_RGB = (255, 120, 0), (60, 150, 230), (230, 40, 150)
SOLID = rr.components.FillMode.Solid
#: Screen sizes (UI points) of the drone markers, trails, links, zone and manoeuvres.
MARKER_PT, TRAIL_PT, LINK_PT, ZONE_PT, MANOEUVRE_PT, POINT_PT = 7.0, 1.5, 1.0, 1.5, 2.5, 2.5


def ui(points: float) -> rr.components.Radius:
    """A radius of ``points`` screen points (independent of the zoom)."""
    return rr.Radius.ui_points(points)


def time_column(t_s: np.ndarray) -> rr.TimeColumn:
    """The ``sim_time`` column of sample times t_s (s)."""
    return rr.TimeColumn(TIMELINE, duration=np.asarray(t_s, dtype=np.float64))


def time_array(t_s: np.ndarray) -> pa.Array:
    """The Arrow array of :func:`time_column` (the same nanoseconds)."""
    return rr.TimeColumn(TIMELINE, duration=np.asarray(t_s, dtype=np.float64)).as_arrow_array()


def send_split(rec: rr.RecordingStream, paths: Sequence[str], counts: Sequence[int] | np.ndarray,
               t_s: np.ndarray | None, columns: Iterable[rr.ComponentColumn]) -> None:
    """Sends many entities' rows, converted to Arrow once: rows ``[o_i, o_i + counts[i])``
    (``o_i`` the sum of the counts before) of the times ``t_s`` (s; None: static) and of every
    column (from an archetype's ``columns()``, rows in entity order) go to ``paths[i]`` as one
    chunk; an entity without rows is skipped.

    The same chunks as one ``rec.send_columns`` (or ``rec.log(..., static=True)``) per
    entity, without converting each entity's values to Arrow on its own (a Python call per
    entity of ~0.1-0.2 ms): the slices are zero-copy views. The chunks go straight to
    ``rerun_bindings.send_arrow_chunk``, the call ``send_columns`` ends with.
    """
    native = rec.to_native()
    times = None if t_s is None else time_array(t_s)
    comps = {c.component_descriptor(): c.as_arrow_array() for c in columns}
    counts = np.asarray(counts, dtype=np.int64)
    starts = (np.cumsum(counts) - counts).tolist()
    for path, a, c in zip(paths, starts, counts.tolist(), strict=True):
        if c:
            rerun_bindings.send_arrow_chunk(
                path, timelines={} if times is None else {TIMELINE: times.slice(a, c)},
                components={d: arr.slice(a, c) for d, arr in comps.items()}, recording=native)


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


def log_static(rec: rr.RecordingStream, n: int, obstacles: tuple[Obstacle, ...], *,
               zone: bool, wind: bool) -> None:
    """Logs what does not change: axes, obstacles, drone shapes and markers and the style of
    every 3-D entity (the drones' labels are logged by :func:`log_labels`).

    Args:
        rec: The recording.
        n: Team size N.
        obstacles: The arena's obstacles.
        zone: Whether the safety zone ring is logged.
        wind: Whether wind arrows are logged.
    """
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for k, obstacle in enumerate(obstacles):
        rec.log(f"world/obstacles/{k}", obstacle_archetype(obstacle), static=True)
    half_arm, half_sec = 0.5 * ARM_LENGTH_M, 0.5 * ARM_SECTION_M
    ones, ids = [1] * n, range(n)
    rgb = np.array([drone_rgb(i) for i in ids], dtype=np.uint8)
    for fmt, columns in (
            ("world/drones/{}/arms", [*rr.Boxes3D.columns(half_sizes=np.tile(
                [[half_arm, half_sec, half_sec], [half_sec, half_arm, half_sec]], (n, 1)))
                .partition([2] * n), *rr.Boxes3D.columns(fill_mode=[SOLID] * n)]),
            ("world/drones/{}/rotors", rr.Ellipsoids3D.columns(
                half_sizes=np.tile([ROTOR_RADIUS_M, ROTOR_RADIUS_M, 0.005], (4 * n, 1)),
                centers=np.tile(ROTOR_CENTERS_B, (n, 1))).partition([4] * n)),
            ("world/drones/{}/marker", rr.Points3D.columns(
                positions=np.zeros((n, 3)), radii=[ui(MARKER_PT)] * n, show_labels=[True] * n)),
            ("world/trails/{}", rr.LineStrips3D.columns(colors=rgb, radii=[ui(TRAIL_PT)] * n)),
            ("world/references/{}", rr.Points3D.columns(
                colors=series.pale(rgb), radii=[ui(POINT_PT)] * n))):
        send_split(rec, [fmt.format(i) for i in ids], ones, None, columns)
    if n >= 2:
        rec.log("world/slots", rr.Points3D.from_fields(radii=ui(POINT_PT),
                                                       colors=[[110, 110, 110]]),
                static=True)
        rec.log("world/links", rr.LineStrips3D.from_fields(radii=ui(LINK_PT),
                                                           colors=[LINK_RGB]), static=True)
        rec.log("plots/separation_m", rr.SeriesLines(names="min separation", colors=[[0, 0, 0]]),
                static=True)
    if zone:
        rec.log("world/safety_zone", rr.LineStrips3D.from_fields(radii=ui(ZONE_PT),
                                                                 colors=[ZONE_RGB]),
                static=True)
    if wind:
        rec.log("world/wind", rr.Arrows3D.from_fields(colors=[[90, 160, 255]], radii=ui(1.0)),
                static=True)
    rec.log("world/sensed", rr.Points3D.from_fields(radii=ui(2.0), colors=[[230, 180, 0]]),
            static=True)
    # The team centroid: a faint point (the 3-D eye follows an entity that has something drawn).
    rec.log("world/team", rr.Points3D([[0.0, 0.0, 0.0]], radii=ui(1.0),
                                      colors=[[0, 0, 0, 60]]), static=True)


def log_labels(rec: rr.RecordingStream, t_s: np.ndarray, leader: np.ndarray, n: int,
               colors: np.ndarray) -> None:
    """Logs the drones' marker labels and colours at times t_s (k,), each row's leader (k,)
    and colours (k, N, 3): the leader is labelled ``"i leader"``, the others ``"i"``."""
    k, lead = len(t_s), np.asarray(leader, dtype=int)
    labels = [f"{i} leader" if j == i else str(i) for i in range(n) for j in lead.tolist()]
    rgb = np.asarray(colors, dtype=np.uint8).transpose(1, 0, 2).reshape(-1, 3)
    send_split(rec, [f"world/drones/{i}/marker" for i in range(n)], [k] * n,
               np.tile(np.asarray(t_s, dtype=np.float64), n),
               rr.Points3D.columns(labels=labels, colors=rgb))


def log_series_styles(rec: rr.RecordingStream,
                      styles: list[tuple[str, str, np.ndarray, str]]) -> None:
    """Logs the legend name, colour and line width (or markers) of each time series
    (statically)."""
    points = [s for s in styles if s[3] == "points"]
    lines = [s for s in styles if s[3] != "points"]
    for group, columns in (
            (lines, lambda g: rr.SeriesLines.columns(
                names=[s[1] for s in g], colors=np.array([s[2] for s in g], dtype=np.uint8),
                widths=[1.0 if s[3] == "thin" else 1.75 for s in g])),
            (points, lambda g: rr.SeriesPoints.columns(
                names=[s[1] for s in g], colors=np.array([s[2] for s in g], dtype=np.uint8),
                marker_sizes=[1.5] * len(g)))):
        if group:
            send_split(rec, [f"plots/{s[0]}" for s in group], [1] * len(group), None,
                       columns(group))


def detour_arc(detour: dict, samples: int = 60) -> np.ndarray:
    """The (x, y) points of a planned half-circle rescue manoeuvre, (samples, 2) m."""
    c, r, side = np.asarray(detour["center_m"], float), detour["radius_m"], detour["side"]
    d = np.asarray(detour.get("direction", [1.0, 0.0]), float)
    nrm = np.array([-d[1], d[0]])
    th = np.linspace(detour["theta_start"], detour["theta_end"], samples)
    return c + r * (-np.cos(th)[:, None] * d + side * np.sin(th)[:, None] * nrm)


def log_summary(rec: rr.RecordingStream, result: Result) -> None:
    """Logs the run's Markdown summary and each planned half-circle manoeuvre."""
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
    tr = result.trajectory
    z = float(np.median(tr.p_ref_W[:, 0, 2])) if len(tr.t_s) else 0.0
    for k, det in enumerate(result.detours):
        arc = detour_arc(det)
        rec.log(f"world/manoeuvres/{k}",
                rr.LineStrips3D([np.column_stack([arc, np.full(len(arc), z)])],
                                radii=ui(MANOEUVRE_PT), colors=[MANOEUVRE_RGB],
                                labels=[f"manoeuvre {k}"], show_labels=True), static=True)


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
