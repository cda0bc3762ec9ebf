"""Streaming metrics: the metrics JSON of a run from its samples, fed in blocks of any size.

:class:`MetricsAccumulator` keeps, per drone, running sums, counts, extrema and the few
"since the last time outside the band" statistics that the figures need, so a run of any
length is measured at full rate in memory that does not grow with its length. The one
exception is the altitude step's steady-state error, the mean over the last 10 % of the step
window: that window's altitudes are kept from the current start of that last 10 % on, 8 bytes
per drone and sample. The window ends when the mission departs (or at the first gust), so it
is short except in hover experiments.

:func:`mjquad.io.metrics.compute` feeds a whole trajectory as one block; a streamed run feeds
blocks of a few hundred control steps. The two agree to round-off (sums are added in a
different order; minima, maxima, counts and first/last crossing times are identical).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numba
import numpy as np
from scipy.spatial.distance import pdist

from mjquad.io import windows
from mjquad.io.result import Result, Route, Trajectory
from mjquad.state import Obstacle
from mjquad.team.mission import Mission


def obstacle_distance(p_W: np.ndarray, ob: Obstacle) -> np.ndarray:
    """Distance from points (..., 3) to the surface of an obstacle (0 inside), m."""
    c = np.asarray(ob.center_m)
    d = p_W - c
    if ob.shape == "box":
        half = 0.5 * np.asarray(ob.size_m)
        q = np.abs(d) - half
        return np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    radius, height = ob.size_m
    radial = np.maximum(np.linalg.norm(d[..., :2], axis=-1) - radius, 0.0)
    vertical = np.maximum(np.abs(d[..., 2]) - 0.5 * height, 0.0)
    return np.hypot(radial, vertical)


def separation_per_sample(p_W: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Smallest distance between two active drones at each sample, (T,) m (inf if none).

    Linear in N: one compiled call for the whole block (:func:`_separation_kernel`, a cell
    grid per sample), with exactly the numbers of :func:`separation_per_sample_reference`
    (scipy's ``pdist``, itself bit for bit ``np.linalg.norm`` of the differences): NaN where
    an active drone's position is NaN (or two infinite coordinates cancel), inf where fewer
    than two drones are active.

    Args:
        p_W: Positions, (T, N, 3) m.
        active: Which drones are running, (T, N).
    """
    p = np.ascontiguousarray(p_W, dtype=np.float64)
    T, N, _ = p.shape
    out = np.full(T, np.inf)
    if N >= 2 and T:
        _separation_kernel(p, np.ascontiguousarray(active, dtype=np.bool_), out)
    return out


def warm_up() -> None:
    """Compiles (first process on a machine, ~3 s) or loads (numba's cache, ~7 ms) the
    separation kernel, so that a run's first block does not pay it."""
    p_W = np.zeros((1, 2, 3))
    separation_per_sample(p_W, np.ones((1, 2), dtype=bool))
    p_W.flags.writeable = False  # a full log's positions shared with perfect estimates
    separation_per_sample(p_W, np.ones((1, 2), dtype=bool))


def separation_per_sample_reference(p_W: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Reference of :func:`separation_per_sample`: scipy's ``pdist`` over every pair of
    active drones per sample (O(N^2) per sample), (T,) m."""
    T, N, _ = p_W.shape
    out = np.full(T, np.inf)
    if N < 2:
        return out
    everyone = active.all(axis=1)
    for k in range(T):
        pts = p_W[k] if everyone[k] else p_W[k][active[k]]
        if len(pts) >= 2:
            out[k] = pdist(pts).min()
    return out


#: Up to this many active drones a sample is measured pair by pair (faster than a grid).
_BRUTE_MAX = 24


@numba.njit(cache=True, nogil=True, fastmath=False)
def _distance(p: np.ndarray, i: int, j: int) -> float:
    """Distance between points i and j of p (M, 3), in ``pdist``'s order of operations."""
    dx, dy, dz = abs(p[i, 0] - p[j, 0]), abs(p[i, 1] - p[j, 1]), abs(p[i, 2] - p[j, 2])
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True, nogil=True, fastmath=False)
def _brute(p: np.ndarray) -> float:
    """Smallest distance over all pairs of p (M >= 2, 3); NaN if any distance is (as
    ``np.min``)."""
    best = np.inf
    for i in range(len(p)):
        for j in range(i + 1, len(p)):
            d = _distance(p, i, j)
            if d != d:
                return d
            best = min(best, d)
    return best


@numba.njit(cache=True, nogil=True, fastmath=False)
def _grid_scan(p: np.ndarray, h: float) -> float:
    """Smallest distance over the pairs of p (M, 3, finite) in the same or adjacent cubic
    cells of side h (m); inf if none. Every pair closer than h is among them."""
    m = len(p)
    lo = np.empty(3)
    cells = np.empty(3, np.int64)
    for a in range(3):
        lo[a] = p[:, a].min()
        cells[a] = int((p[:, a].max() - lo[a]) / h) + 1
    cid = np.empty((m, 3), np.int64)
    key = np.empty(m, np.int64)
    for i in range(m):
        for a in range(3):
            cid[i, a] = min(int((p[i, a] - lo[a]) / h), cells[a] - 1)
        key[i] = (cid[i, 0] * cells[1] + cid[i, 1]) * cells[2] + cid[i, 2]
    ncell = cells[0] * cells[1] * cells[2]
    start = np.zeros(ncell + 1, np.int64)
    for i in range(m):
        start[key[i] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    order = np.empty(m, np.int64)
    pos = np.empty(m, np.int64)  # where each point sits in ``order``
    fill = start[:-1].copy()
    for i in range(m):
        order[fill[key[i]]] = i
        pos[i] = fill[key[i]]
        fill[key[i]] += 1
    best = np.inf
    for i in range(m):
        for ox in range(max(cid[i, 0] - 1, 0), min(cid[i, 0] + 2, cells[0])):
            for oy in range(max(cid[i, 1] - 1, 0), min(cid[i, 1] + 2, cells[1])):
                for oz in range(max(cid[i, 2] - 1, 0), min(cid[i, 2] + 2, cells[2])):
                    c = (ox * cells[1] + oy) * cells[2] + oz
                    for b in range(start[c], start[c + 1]):
                        j = order[b]
                        if b > pos[i]:
                            best = min(best, _distance(p, i, j))
    return best


@numba.njit(cache=True, nogil=True, fastmath=False)
def _grid(p: np.ndarray) -> float:
    """Smallest distance over all pairs of p (M >= 2, 3, finite) via a cell grid of about M
    cells: exact once the best pair found is within half a cell (a pair closer than it is
    then in adjacent cells); otherwise the cells grow and the scan is repeated."""
    m = len(p)
    ext = np.empty(3)
    for a in range(3):
        ext[a] = p[:, a].max() - p[:, a].min()
    x, y, z = ext[0], ext[1], ext[2]
    longest = max(x, y, z)
    if longest == 0.0:
        return 0.0  # all at one point
    h = max((x * y * z / m) ** (1.0 / 3.0), math.sqrt(max(x * y, y * z, x * z) / m),
            longest / m)  # at most about 7 M cells
    if not (np.isfinite(h) and np.isfinite(longest)):
        return _brute(p)
    while True:
        best = _grid_scan(p, h)
        if best <= 0.5 * h:
            return best
        h = 2.1 * best if best < np.inf else 2.0 * h


@numba.njit(cache=True, nogil=True, fastmath=False)
def _separation_kernel(p_W: np.ndarray, active: np.ndarray, out: np.ndarray) -> None:
    """Fills out (T,) with the smallest distance between two active drones per sample (left
    as is where fewer than two are active); see :func:`separation_per_sample`."""
    T, N = active.shape
    pts = np.empty((N, 3))
    for k in range(T):
        m, nan, infinite = 0, False, False
        for i in range(N):
            if active[k, i]:
                for a in range(3):
                    v = p_W[k, i, a]
                    pts[m, a] = v
                    if v != v:
                        nan = True
                    elif not np.isfinite(v):
                        infinite = True
                m += 1
        if m < 2:
            continue
        if nan:
            out[k] = np.nan
        elif infinite or m <= _BRUTE_MAX:
            out[k] = _brute(pts[:m])
        else:
            out[k] = _grid(pts[:m])


class Derived(NamedTuple):
    """Per-sample figures computed while measuring a block (the recorder plots them).

    Attributes:
        separation_m: Smallest distance between two running drones, (k,) m (inf if none).
        formation_error_m: Distance of each drone from its ideal slot, (k, N) m.
    """

    separation_m: np.ndarray
    formation_error_m: np.ndarray


class _Sums:
    """Sum of squares, count and maximum per drone over a selection of samples."""

    def __init__(self, n: int) -> None:
        self.sq, self.n, self.max = np.zeros(n), np.zeros(n, dtype=np.int64), np.full(n, -np.inf)

    def add(self, x: np.ndarray, sel: np.ndarray, reset: np.ndarray | None = None) -> None:
        """Adds x (k, N) where sel (k, N); drones with ``reset`` start again from this block."""
        sq = np.where(sel, x * x, 0.0).sum(axis=0)
        n = sel.sum(axis=0)
        mx = np.where(sel, x, -np.inf).max(axis=0) if len(x) else np.full(x.shape[1], -np.inf)
        if reset is None:
            reset = np.zeros(len(n), dtype=bool)
        self.sq = np.where(reset, sq, self.sq + sq)
        self.n = np.where(reset, n, self.n + n)
        self.max = np.where(reset, mx, np.maximum(self.max, mx))

    def rms(self, i: int) -> float | None:
        return float(np.sqrt(self.sq[i] / self.n[i])) if self.n[i] else None

    def peak(self, i: int) -> float | None:
        return float(self.max[i]) if self.n[i] else None


class MetricsAccumulator:
    """The metrics of a run from its samples, fed in order in blocks (:meth:`update`).

    Args:
        route: The nominal mission path.
        n_drones: Team size N.
        initial_p_W: Positions at the start of the run, (N, 3) m (the step's y0).
        obstacles: The arena's obstacles.
        hull_radius_m: Horizontal radius of a drone's hull, m.
        gust_windows: (start_s, end_s, sign) of every gust the run may see, in time order
            (a superset of the Result's; :meth:`finish` keeps those the Result lists).
    """

    def __init__(self, *, route: Route, n_drones: int, initial_p_W: np.ndarray,
                 obstacles: tuple[Obstacle, ...] = (), hull_radius_m: float = 0.0,
                 gust_windows: tuple[tuple[float, float, float], ...] = ()) -> None:
        warm_up()  # the separation kernel: loaded here, at reset, not in the first block
        self.mission = Mission(**dataclasses.asdict(route))
        n = self.n = int(n_drones)
        self.moving = self.mission.length_m > 0
        self.depart_s = self.mission.depart_s
        self.track_from_s = self.depart_s if self.moving else 0.0
        t_end = self.depart_s if self.moving else math.inf
        if gust_windows:  # the step response is measured before the first gust
            t_end = min(t_end, gust_windows[0][0])
        self.obstacles, self.hull_radius_m = tuple(obstacles), float(hull_radius_m)
        self.step = windows.StepWindow(np.asarray(initial_p_W, dtype=float)[:, 2], t_end)
        self.gusts = windows.GustWindows(tuple(gust_windows), n)
        self.track, self.settled = _Sums(n), _Sums(n)
        self.form, self.team_form = _Sums(n), _Sums(1)
        self.samples, self.t_first, self.t_last, self.dt = 0, math.nan, math.nan, math.nan
        self.sep_min, self.clear_min = math.inf, math.inf
        self.flown_m, self.off_path, self.lead_prev = 0.0, 0, None
        self.last_p_W = self.last_active = None
        self.last_leader = -1

    @classmethod
    def for_result(cls, result: Result) -> MetricsAccumulator:
        """An accumulator for a finished Result (its gust windows are the ones planned)."""
        return cls(route=result.route, n_drones=result.trajectory.n_drones,
                   initial_p_W=result.initial_p_W, obstacles=result.obstacles,
                   hull_radius_m=result.hull_radius_m, gust_windows=result.gust_windows)

    def update(self, tr: Trajectory) -> Derived:
        """Measures the next k samples (a Trajectory of k rows, after the previous ones)."""
        t, k, n = np.asarray(tr.t_s, dtype=float), len(tr.t_s), self.n
        if k == 0:
            return Derived(np.zeros(0), np.zeros((0, n)))
        if self.samples == 0:
            self.t_first = float(t[0])
            self.step.start(tr.p_ref_W[0, :, 2])
        if self.samples < 2 <= self.samples + k:
            self.dt = float(t[1 - self.samples] - self.t_first)
        self.samples += k
        self.t_last = float(t[-1])
        active = np.asarray(tr.active, dtype=bool)
        err = np.linalg.norm(tr.p_W - tr.p_ref_W, axis=2)
        last_out = self.step.update(t, tr.p_W[:, :, 2])  # (N,) block index, -1: none
        track = (t >= self.track_from_s)[:, None] & active
        self.track.add(err, track)
        if not self.moving:  # hover: tracking is measured once the step has settled
            rows = np.arange(k)[:, None]
            self.settled.add(err, track & (rows > last_out[None]), reset=last_out >= 0)
        leader = np.asarray(tr.leader, dtype=int)
        follower = active & (np.arange(n)[None] != leader[:, None]) & (t >= self.track_from_s)[
            :, None]
        form = np.linalg.norm(tr.p_W - tr.slot_W, axis=2)
        self.form.add(form, follower)
        self.team_form.add(form.reshape(-1, 1), follower.reshape(-1, 1))
        self.gusts.update(t, np.where(active, err, np.nan))
        sep = separation_per_sample(tr.p_W, active)
        self.sep_min = min(self.sep_min, float(sep.min()))
        if self.obstacles and active.any():
            pts = tr.p_W[active]
            self.clear_min = min(self.clear_min,
                                 min(float(obstacle_distance(pts, ob).min())
                                     for ob in self.obstacles))
        if self.moving:
            self._route(t, tr.p_W[np.arange(k), leader])
        self.last_p_W, self.last_active = tr.p_W[-1].copy(), active[-1].copy()
        self.last_leader = int(leader[-1])
        return Derived(sep, form)

    def _route(self, t: np.ndarray, lead_p: np.ndarray) -> None:
        flying = t >= self.depart_s
        seq = lead_p if self.lead_prev is None else np.concatenate([self.lead_prev[None], lead_p])
        steps = np.linalg.norm(np.diff(seq[:, :2], axis=0), axis=1)
        self.flown_m += float(steps[flying[len(t) - len(steps):]].sum())
        if flying.any():
            _, off = self.mission.project(lead_p[flying, :2])
            self.off_path += int(np.count_nonzero(off > 1.0))
        self.lead_prev = lead_p[-1].copy()

    def finish(self, result: Result) -> dict[str, Any]:
        """The metrics document (as :func:`mjquad.io.metrics.compute` returns it).

        Args:
            result: The run's Result: status, events, counters, roles and gust windows
                (its trajectory may be decimated; it is not read).
        """
        n, any_t = self.n, self.samples > 0
        alt = self.step.finish()
        drones = []
        for i in range(n):
            a = alt[i]
            track = self.settled if (not self.moving and a["settling_time_s"] is not None) \
                else self.track
            drones.append({
                "id": i,
                "role": result.roles[i],
                "failed": bool(not self.last_active[i]) if any_t else False,
                "tracking_error_rms_m": track.rms(i),
                "max_deviation_m": track.peak(i),
                "formation_error_rms_m": self.form.rms(i),
                "formation_error_max_m": self.form.peak(i),
                "altitude": a,
                "gusts": self.gusts.finish(i, result.gust_windows, self.t_last),
            })
        clearance = None
        if self.obstacles and any_t and math.isfinite(self.clear_min):
            clearance = self.clear_min - self.hull_radius_m
        leader = self.last_leader if any_t else result.roles.index("leader")
        complete = result.status == "completed" and any_t and bool(
            np.linalg.norm(self.last_p_W[leader] - self.mission.points[-1]) < 2.0)
        route = {"path_length_overhead": None, "time_off_path_s": None}
        if self.moving and self.samples >= 2:
            route = {"path_length_overhead": self.flown_m / self.mission.length_m - 1.0,
                     "time_off_path_s": float(self.off_path * self.dt)}
        return {
            "scenario": result.scenario,
            "controller": result.controller,
            "seed": result.seed,
            "status": result.status,
            "message": result.message,
            "sim_time_s": result.sim_time_s,
            "wall_time_s": result.wall_time_s,
            "real_time_factor": (result.sim_time_s / result.wall_time_s
                                 if result.wall_time_s else None),
            "physics_steps": result.physics_steps,
            "n_drones": n,
            "counters": dict(result.counters),
            "team": {
                "min_separation_m": (self.sep_min if n >= 2 and math.isfinite(self.sep_min)
                                     else None),
                "min_obstacle_clearance_m": clearance,
                "collisions": sum(1 for e in result.events if e.kind == "collision"),
                "formation_error_rms_m": self.team_form.rms(0),
                "formation_error_max_m": self.team_form.peak(0),
                "mission_complete": complete,
                **route,
            },
            "detours": [dict(d) for d in result.detours],
            "drones": drones,
            "events": [dataclasses.asdict(e) for e in result.events],
        }
