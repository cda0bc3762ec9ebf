"""Named metrics of a run, as written to the metrics JSON (null where a figure does not apply)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from mjquad.io.result import Result
from mjquad.io.stepresponse import step_metrics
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


def min_pairwise_separation(p_W: np.ndarray, active: np.ndarray) -> float | None:
    """Smallest distance between two active drones over all samples, m (None if N < 2)."""
    T, N, _ = p_W.shape
    if N < 2 or T == 0:
        return None
    best = np.inf
    iu = np.triu_indices(N, 1)
    for k in range(T):
        d = np.linalg.norm(p_W[k, :, None, :] - p_W[k, None, :, :], axis=-1)[iu]
        both = (active[k][:, None] & active[k][None, :])[iu]
        if both.any():
            best = min(best, float(d[both].min()))
    return None if not np.isfinite(best) else best


def attach(result: Result) -> Result:
    """Returns ``result`` with its ``metrics`` filled in."""
    return dataclasses.replace(result, metrics=compute(result))


def compute(result: Result) -> dict[str, Any]:
    """The metrics JSON document of a run, from the Result alone."""
    tr = result.trajectory
    mission = Mission(**dataclasses.asdict(result.route))
    n = tr.n_drones
    t = tr.t_s
    # Altitude step: from the start to the mission altitude; window ends when the mission departs.
    t_end_step = mission.depart_s if mission.length_m > 0 else np.inf
    if result.gust_windows and len(t):  # the step response is measured before the first gust
        t_end_step = min(t_end_step, result.gust_windows[0][0])
    win = t < t_end_step
    track = t >= (mission.depart_s if mission.length_m > 0 else 0.0)
    leader_at = tr.leader if len(t) else np.zeros(0, int)
    follower = tr.active & (np.arange(n)[None, :] != leader_at[:, None]) & track[:, None]
    form = np.linalg.norm(tr.p_W - tr.slot_W, axis=2)
    drones = []
    for i in range(n):
        z = tr.p_W[:, i, 2]
        alt = dict(rise_time_s=None, overshoot_pct=None, settling_time_s=None,
                   steady_state_error_m=None, noise_std_m=None)
        if win.sum() > 2:
            sm = step_metrics(np.concatenate([[0.0], t[win]]),
                              np.concatenate([[float(result.initial_p_W[i, 2])], z[win]]),
                              float(tr.p_ref_W[0, i, 2]))
            alt.update(rise_time_s=sm.rise_time_s, overshoot_pct=sm.overshoot_pct,
                       settling_time_s=sm.settling_time_s,
                       steady_state_error_m=sm.steady_state_error_m)
            if sm.settling_time_s is not None:
                settled = win & (t >= sm.settling_time_s)
                if settled.sum() > 2:
                    alt["noise_std_m"] = float(np.std(z[settled]))
        err = np.linalg.norm(tr.p_W[:, i] - tr.p_ref_W[:, i], axis=1)
        sel = track & tr.active[:, i]
        if mission.length_m == 0 and alt["settling_time_s"] is not None:
            sel = sel & (t >= alt["settling_time_s"])
        drones.append({
            "id": i,
            "role": result.roles[i],
            "failed": bool(not tr.active[-1, i]) if len(t) else False,
            "tracking_error_rms_m": _rms(err[sel]),
            "max_deviation_m": float(err[sel].max()) if sel.any() else None,
            "formation_error_rms_m": _rms(form[follower[:, i], i]),
            "formation_error_max_m": (float(form[follower[:, i], i].max())
                                      if follower[:, i].any() else None),
            "altitude": alt,
            "gusts": _gust_metrics(result.gust_windows, t, err, tr.active[:, i]),
        })
    clearance = None
    running = tr.active
    if result.obstacles and len(t) and running.any():
        # Hull surface to obstacle surface, over running drones.
        clearance = float(min(obstacle_distance(tr.p_W[running], ob).min()
                              for ob in result.obstacles)) - result.hull_radius_m
    form_err = form[follower] if follower.any() else None
    leader = int(leader_at[-1]) if len(t) else result.roles.index("leader")
    complete = result.status == "completed" and len(t) > 0 and bool(
        np.linalg.norm(tr.p_W[-1, leader] - mission.points[-1]) < 2.0)
    return {
        "scenario": result.scenario,
        "controller": result.controller,
        "seed": result.seed,
        "status": result.status,
        "message": result.message,
        "sim_time_s": result.sim_time_s,
        "wall_time_s": result.wall_time_s,
        "real_time_factor": result.sim_time_s / result.wall_time_s if result.wall_time_s else None,
        "physics_steps": result.physics_steps,
        "n_drones": n,
        "counters": dict(result.counters),
        "team": {
            "min_separation_m": min_pairwise_separation(tr.p_W, tr.active),
            "min_obstacle_clearance_m": clearance,
            "collisions": sum(1 for e in result.events if e.kind == "collision"),
            "formation_error_rms_m": _rms(form_err) if form_err is not None else None,
            "formation_error_max_m": float(form_err.max()) if form_err is not None else None,
            "mission_complete": complete,
            **_route_metrics(tr, mission, leader_at, t),
        },
        "detours": [dict(d) for d in result.detours],
        "drones": drones,
        "events": [dataclasses.asdict(e) for e in result.events],
    }


def gust_response(t: np.ndarray, err: np.ndarray, windows, *, band_m: float = 0.05) -> list:
    """Deviation during each gust and the recovery time after it.

    Args:
        t: Sample times, (T,) s.
        err: Distance from the reference, (T,) m.
        windows: (start_s, end_s, sign) of each gust.
        band_m: Recovered once the deviation is back within this much of its pre-gust level
            (mean over the second before the gust) and stays there until the next gust.
    """
    out = []
    for k, (start, end, sign) in enumerate(windows):
        during = (t >= start) & (t < end)
        if not during.any():
            continue
        before = (t >= start - 1.0) & (t < start)
        level = float(err[before].mean()) if before.any() else 0.0
        nxt = windows[k + 1][0] if k + 1 < len(windows) else np.inf
        after = np.flatnonzero((t >= end) & (t < nxt))
        recovery = None
        if after.size:
            outside = np.flatnonzero(err[after] > level + band_m)
            if outside.size == 0:
                recovery = 0.0
            elif outside[-1] < after.size - 1:
                recovery = float(t[after[outside[-1] + 1]] - end)
        out.append({"start_s": float(start), "end_s": float(end), "sign": float(sign),
                    "rms_deviation_m": _rms(err[during]),
                    "peak_deviation_m": float(err[(t >= start) & (t < min(nxt, end + 5.0))]
                                              .max()),
                    "recovery_time_s": recovery})
    return out


def _gust_metrics(windows, t: np.ndarray, err: np.ndarray, active: np.ndarray):
    if not windows or len(t) == 0:
        return None
    complete = [w for w in windows if w[1] <= t[-1] + 1e-9]
    gusts = gust_response(t, np.where(active, err, np.nan), complete)
    if not gusts:
        return None
    rec = [g["recovery_time_s"] for g in gusts]
    return {"per_gust": gusts,
            "rms_deviation_m": _rms(np.array([g["rms_deviation_m"] for g in gusts])),
            "peak_deviation_m": max(g["peak_deviation_m"] for g in gusts),
            "max_recovery_time_s": None if None in rec else max(rec)}


def _route_metrics(tr, mission, leader_at: np.ndarray, t: np.ndarray) -> dict[str, Any]:
    """Path-length overhead and time off the nominal path of the leading drone."""
    if mission.length_m == 0 or len(t) < 2:
        return {"path_length_overhead": None, "time_off_path_s": None}
    lead_p = tr.p_W[np.arange(len(t)), leader_at]
    flying = t >= mission.depart_s
    steps = np.linalg.norm(np.diff(lead_p[:, :2], axis=0), axis=1)[flying[1:]]
    flown = float(steps.sum())
    _, off = mission.project(lead_p[flying, :2])
    dt = float(t[1] - t[0])
    return {"path_length_overhead": flown / mission.length_m - 1.0,
            "time_off_path_s": float(np.count_nonzero(off > 1.0) * dt)}


def _rms(x: np.ndarray | None) -> float | None:
    if x is None or x.size == 0:
        return None
    return float(np.sqrt(np.mean(np.square(x))))


def write_json(metrics: dict[str, Any], path: str | Path) -> Path:
    """Writes the metrics document (non-finite numbers become null)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(clean(metrics), indent=2) + "\n")
    return path


def clean(x: Any) -> Any:
    """``x`` with numpy scalars as Python numbers and non-finite floats as None (JSON-ready)."""
    if isinstance(x, dict):
        return {k: clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [clean(v) for v in x]
    if isinstance(x, float | np.floating):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x
