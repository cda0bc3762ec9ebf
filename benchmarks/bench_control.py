"""Per-control-step cost of sensors, controller and mixer: compiled kernels against numpy.

Times, for N = 1, 10, 100 drones on random states and references, the three calls of one
control step the task makes (``sensors.sample`` of the perfect sensors, ``controller.compute``
for PID and backstepping, ``mixer.speeds_from_u``), each on the compiled path
(:mod:`mjquad.physics.compiled`, :mod:`mjquad.control.kernel`) and on the numpy reference, in
the same process (min over repeats), and prints microseconds per call and the ratio. Also
prints the first-run compile / cache-load time of the kernels.

Usage:
    python benchmarks/bench_control.py [--sizes 1 10 100] [--repeats 7] [--calls 2000]

Measured numbers belong in the README; nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mjquad.control.backstepping import BacksteppingController
from mjquad.control.pid import PIDController
from mjquad.io import gains as gains_mod
from mjquad.physics import compiled
from mjquad.physics.mixer import Mixer
from mjquad.physics.sensors import PerfectSensors
from mjquad.state import Measurement, Reference, TeamState


def team_inputs(n: int, rng: np.random.Generator):
    """A random team state near hover, its measurement and a reference."""
    rpy = rng.normal(0.0, 0.1, (n, 3))
    q = np.column_stack([np.ones(n), 0.5 * rpy])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    state = TeamState(rng.normal(0, 1, (n, 3)), q, rng.normal(0, 1, (n, 3)),
                      rng.normal(0, 0.3, (n, 3)))
    rpm = rng.uniform(2500.0, 3500.0, (n, 4))
    meas = Measurement(state.p_W, state.v_W, rpy, rng.normal(0, 0.3, (n, 3)), state.w_B, rpm)
    ref = Reference(rng.normal(0, 1, (n, 3)), rng.normal(0, 1, (n, 3)),
                    rng.normal(0, 1, (n, 3)), rng.uniform(-3, 3, n))
    return state, meas, ref, rpm


def best_us(fn, calls: int, repeats: int) -> float:
    """Minimum over ``repeats`` of the mean time of ``calls`` calls, us."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return 1e6 * best


def params():
    """The OS4's parameters from the compiled model."""
    from mjquad import sim
    from mjquad.physics.arena import TeamArena

    arena = TeamArena(n_drones=1, physics_timestep_s=0.005)
    return sim.vehicle_params(sim.compile_arena(arena), arena)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()
    load_s = compiled.warm_up()
    print(f"kernels compiled or loaded in {load_s:.2f} s (first process on a machine compiles; "
          "later ones load numba's cache)")
    p = params()
    rng = np.random.default_rng(0)
    print(f"{'N':>4} {'call':<24} {'numpy us':>9} {'compiled us':>12} {'ratio':>7}")
    for n in args.sizes:
        time_team(n, p, rng, args)


def time_team(n: int, p, rng: np.random.Generator, args) -> None:
    """Prints the rows of one team size."""
    state, meas, ref, rpm = team_inputs(n, rng)
    rows = []
    sensors = {c: PerfectSensors() for c in (False, True)}
    for c, s in sensors.items():
        s.compiled = c
    rows.append(("sensors.sample", *(lambda s=s: s.sample(state, rpm)
                                     for s in sensors.values())))
    for kind, cls in (("pid", PIDController), ("backstepping", BacksteppingController)):
        g = gains_mod.load(kind, "default")
        ctrls = [cls(p, g, compiled=c) for c in (False, True)]
        for ctl in ctrls:
            ctl.reset(n)
        rows.append((f"{kind}.compute", *(lambda c=c: c.compute(meas, ref, 0.01)
                                          for c in ctrls)))
    u = ctrls[1].compute(meas, ref, 0.01)
    active = np.ones(n, dtype=bool)
    mixers = [Mixer(p, compiled=c) for c in (False, True)]
    rows.append(("mixer.speeds_from_u", *(lambda m=m: m.speeds_from_u(u, active=active)
                                          for m in mixers)))
    total = [0.0, 0.0]
    for name, ref_fn, fast_fn in rows:
        a = best_us(ref_fn, args.calls, args.repeats)
        b = best_us(fast_fn, args.calls, args.repeats)
        if name != "pid.compute":
            total[0] += a
            total[1] += b
        print(f"{n:>4} {name:<24} {a:9.1f} {b:12.1f} {a / b:7.1f}")
    print(f"{n:>4} {'step (backstepping)':<24} {total[0]:9.1f} {total[1]:12.1f} "
          f"{total[0] / total[1]:7.1f}")


if __name__ == "__main__":
    main()
