"""What a peer driver takes on its command line and prints: shared by the drivers in this folder.

A driver runs inside its peer's own virtual environment (it never imports mjquad) and flies one
team of ``--n`` quadrotors for ``--duration`` simulated seconds: each drone starts at rest at
z = 0 and holds a position setpoint ``--altitude`` metres above its start (a take-off step and
a hover). It prints one JSON object on one stdout line (keys in :func:`emit`); anything else
goes to stderr. The timed loop's wall time gives the real-time factor; its CPU time (this
process, all threads) gives one that other work on a shared machine disturbs less.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from importlib import metadata


def parse(description: str, modes: tuple[str, ...] = ("default",)) -> argparse.Namespace:
    """The common driver arguments.

    Args:
        description: The driver's one-line description.
        modes: The ``--mode`` values the driver accepts (its first is the default).

    Returns:
        n (drones), duration (s), dt (physics step, s), control_dt (s), altitude (m), mode.
    """
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--n", type=int, required=True, help="drones in the team")
    ap.add_argument("--duration", type=float, required=True, help="simulated seconds")
    ap.add_argument("--dt", type=float, required=True, help="physics step, s")
    ap.add_argument("--control-dt", type=float, required=True, help="control period, s")
    ap.add_argument("--altitude", type=float, required=True, help="setpoint above start, m")
    ap.add_argument("--mode", choices=modes, default=modes[0])
    args = ap.parse_args()
    if args.n < 1 or args.duration <= 0 or args.dt <= 0 or args.control_dt < args.dt:
        ap.error(f"need n >= 1, duration > 0 and control_dt >= dt > 0, got n={args.n}, "
                 f"duration={args.duration}, dt={args.dt}, control_dt={args.control_dt}")
    return args


def rate_hz(period_s: float, what: str) -> int:
    """``1 / period_s`` as a whole number of Hz.

    Raises:
        SystemExit: if the period is not the inverse of an integer (to 1e-9).
    """
    hz = round(1.0 / period_s)
    if abs(hz * period_s - 1.0) > 1e-9:
        sys.exit(f"{what} = {period_s} s is not 1/k s for a whole k (this peer takes Hz)")
    return hz


class Timer:
    """Wall time and this process's CPU time (all threads) of a ``with`` block, s."""

    wall_s = cpu_s = 0.0

    def __enter__(self) -> Timer:
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall_s = time.perf_counter() - self.wall0
        self.cpu_s = time.process_time() - self.cpu0


def emit(package: str, *, n: int, sim_s: float, timed: Timer, setup_s: float,
         compile_s: float | None, z_err_m: float, xy_drift_m: float, flies: str) -> None:
    """Prints one run's result as one JSON line on stdout.

    Args:
        package: The PyPI name of the peer (its installed version is looked up).
        n: Drones flown.
        sim_s: Simulated seconds in the timed loop, s.
        timed: The timed loop's wall and CPU time.
        setup_s: Wall time to build the simulation (not in ``timed``), s.
        compile_s: Wall time of the first, compiling step (JIT peers; not in ``timed``), s.
        z_err_m: Largest |z - setpoint| over the team at the end, m.
        xy_drift_m: Largest horizontal distance from the start over the team at the end, m.
        flies: One line: model, controller, rates, integrator, vectorised or not.
    """
    print(json.dumps({
        "package": package, "version": metadata.version(package), "n": n,
        "sim_s": sim_s, "wall_s": timed.wall_s, "rtf": sim_s / timed.wall_s,
        "cpu_s": timed.cpu_s, "rtf_cpu": sim_s / timed.cpu_s, "setup_s": setup_s,
        "compile_s": compile_s, "z_err_m": z_err_m, "xy_drift_m": xy_drift_m, "flies": flies,
    }), flush=True)
