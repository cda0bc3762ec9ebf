"""Text that the CLI prints: run summaries and comparison and tuning tables (no I/O here)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from mjquad.io.result import Result


def fmt(v: float | None, unit: str = "", digits: int = 3) -> str:
    """A number with ``digits`` decimals and a unit, or ``n/a``."""
    return "n/a" if v is None else f"{v:.{digits}f}{unit}"


def run_summary(result: Result) -> str:
    """One screen about a finished run: status, timing, team and per-drone figures."""
    m = result.metrics
    team = m["team"]
    lines = [
        f"scenario {result.scenario}  controller {result.controller}  seed {result.seed}  "
        f"drones {m['n_drones']}",
        f"status   {result.status}" + (f" ({result.message})" if result.message else ""),
        f"time     {m['sim_time_s']:.2f} s simulated in {m['wall_time_s']:.2f} s "
        f"({m['real_time_factor']:.1f}x real time, {m['physics_steps']} physics steps)",
    ]

    lines.append(f"team     min separation {fmt(team['min_separation_m'], ' m')}, "
                 f"min obstacle clearance {fmt(team['min_obstacle_clearance_m'], ' m')}, "
                 f"collisions {team['collisions']}, mission complete {team['mission_complete']}")
    for d in m["drones"][:10]:
        a = d["altitude"]
        lines.append(
            f"drone {d['id']:<3} {d['role']:<8} tracking RMS {fmt(d['tracking_error_rms_m'], ' m')}"
            f"  altitude: rise {fmt(a['rise_time_s'], ' s')}, overshoot "
            f"{fmt(a['overshoot_pct'], ' %')}, settling {fmt(a['settling_time_s'], ' s')}")
    if len(m["drones"]) > 10:
        lines.append(f"... and {len(m['drones']) - 10} more drones in the metrics JSON")
    sat = m["counters"]
    if any(sat.values()):
        lines.append("saturation " + ", ".join(f"{k} {v}" for k, v in sat.items()))
    return "\n".join(lines)


def compare_table(results: Sequence[Result]) -> str:
    """Altitude step and tracking figures of drone 0, one row per controller."""
    lines = [f"{'controller':<14}{'status':<11}{'rise s':>8}{'overshoot %':>13}{'settling s':>12}"
             f"{'tracking RMS m':>16}"]
    for r in results:
        d = r.metrics["drones"][0]
        a = d["altitude"]
        shown = [fmt(v) for v in (a["rise_time_s"], a["overshoot_pct"], a["settling_time_s"],
                                  d["tracking_error_rms_m"])]
        lines.append(f"{r.controller:<14}{r.status:<11}{shown[0]:>8}{shown[1]:>13}"
                     f"{shown[2]:>12}{shown[3]:>16}")
    return "\n".join(lines)


def tune_table(res: Any, tests: Sequence[str], before: dict, after: dict) -> str:
    """Cost terms before and after tuning, and each test's step-response figures."""
    lines = [f"{'':<10}{'cost':>9}{'mse':>9}{'overshoot':>11}{'unstable':>10}"]
    for name, c, terms in (("before", res.before_cost, res.before_terms),
                           ("after", res.after_cost, res.after_terms)):
        lines.append(f"{name:<10}{c:>9.4f}{terms['mse']:>9.4f}{terms['overshoot']:>11.4f}"
                     f"{terms['unstable']:>10.1f}")
    for test in tests:
        for name, m in (("before", before[test]), ("after", after[test])):
            lines.append(f"{test:<9}{name:<7} rise {fmt(m['rise_time_s'])} s, overshoot "
                         f"{fmt(m['overshoot_pct'])} %, settling {fmt(m['settling_time_s'])} s, "
                         f"mse {fmt(m['mse'])}")
    return "\n".join(lines)
