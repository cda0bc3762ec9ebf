"""Hover benchmark: simulated seconds per wall second for teams of N, against bare mj_step.

Runs the built-in `hover` scenario (recording off) for N = 1, 10, 100 drones and, in the same
process, times bare `mujoco.mj_step` on the very model the simulation compiled (same timestep,
drones held in hover by constant ctrl and xfrc_applied, no Python in the loop). Prints real-time
factors, the per-drone cost and the overhead ratio. Usage:

    python benchmarks/bench_hover.py [--duration 10] [--sizes 1 10 100] [--site]

``--site`` also runs the site-transmission model (os4.xml's actuators as written), whose
`mj_transmission` cost grows with N^2.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import mujoco
import numpy as np

from mjquad import sim
from mjquad.io import scenario


def bare_step_rate(model: mujoco.MjModel, task, steps: int) -> float:
    """Physics steps per wall second of bare mj_step on `model`, drones in hover."""
    data = mujoco.MjData(model)
    params = task.params
    view = task.view
    data.qpos[view.qpos_idx[:, 2]] = 5.0
    data.ctrl[view.thrust_ids] = params.hover_thrust_n
    data.ctrl[view.drag_ids] = params.drag_ratio_m * params.hover_thrust_n
    if task.linear:
        data.xfrc_applied[view.body_ids, 2] = params.mass_kg * params.gravity_mps2
    mujoco.mj_forward(model, data)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100])
    ap.add_argument("--site", action="store_true", help="also run site transmissions")
    args = ap.parse_args()
    base = scenario.load("hover")
    modes = [True, False] if args.site else [True]
    print(f"hover, {args.duration:g} s simulated, physics dt {base.physics.timestep_s} s, "
          f"control dt {base.physics.control_timestep_s} s")
    print(f"{'transmission':>12} {'N':>4} {'sim s/wall s':>13} {'drone-s/wall s':>15} "
          f"{'bare mj_step x RT':>18} {'ratio':>6}")
    per_drone = {}
    for linear in modes:
        for n in args.sizes:
            sc = dataclasses.replace(base, duration_s=args.duration,
                                     team=dataclasses.replace(base.team, size=n, spacing_m=3.0))
            built = sim.build(sc, linear_transmission=linear)
            result = sim.execute(built)
            rtf = result.sim_time_s / result.wall_time_s
            model = built.env.physics.model.ptr
            bare = bare_step_rate(model, built.task, min(result.physics_steps, 20000))
            bare_rtf = bare * model.opt.timestep
            per_drone[(linear, n)] = rtf * n
            name = "joint+xfrc" if linear else "site"
            print(f"{name:>12} {n:>4} {rtf:>13.1f} {rtf * n:>15.1f} {bare_rtf:>18.1f} "
                  f"{bare_rtf / rtf:>6.1f}")
    for linear in modes:
        if (linear, 10) in per_drone and (linear, 100) in per_drone:
            cost = per_drone[(linear, 10)] / per_drone[(linear, 100)]
            print(f"per-drone cost at N=100 / N=10 ({'joint+xfrc' if linear else 'site'}): "
                  f"{cost:.2f}")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
