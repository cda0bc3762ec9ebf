"""Tuning throughput: evaluations per second of batched step-response rollouts.

Evaluates generations of 200 candidates (the seed's population) for each loop, after one
warm-up generation that compiles the world, and extrapolates the paper's budget of 800
generations. Also prints the bare ``mj_step`` rate of the same compiled world, measured in
the same run, and the genetic algorithm's own time per generation (selection, crossover,
mutation; no flights). ``--workers 2`` flies the chunks of each generation in two processes
(the bare rate is then that of one chunk's world, times the number of chunks). The
``mission`` loop (take-offs from the floor and legs, 10 s, plus the gust and heading tests)
flies three worlds per chunk; the bare rate is that of its first (the take-off world).
``--reference`` flies TeamTask's hooks instead of the fused compiled step
(:mod:`mjquad.tuning.fused`). Usage: ``python benchmarks/bench_tuning.py [--controller pid]
[--generations 3] [--workers 2] [--loops mission all] [--reference]``.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from mjquad import tuning
from mjquad.io import gains
from mjquad.optim import GAOptions, ga
from mjquad.tuning.cases import MISSION_DURATION_S


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="pid", choices=("pid", "backstepping"))
    ap.add_argument("--generations", type=int, default=3)
    ap.add_argument("--population", type=int, default=200)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--loops", nargs="+", default=["altitude", "attitude", "all", "mission"],
                    choices=tuple(tuning.LOOP_TESTS))
    ap.add_argument("--reference", action="store_true",
                    help="fly the reference hooks instead of the fused compiled step")
    args = ap.parse_args()
    D, gens = 9, 50
    t0 = time.perf_counter()
    ga(lambda X: np.sum(X**2, axis=1), np.full(D, -3.0), np.full(D, 3.0),
       np.random.default_rng(0), GAOptions(population_size=args.population,
                                           max_generations=gens))
    print(f"ga bookkeeping: {1e3 * (time.perf_counter() - t0) / gens:.2f} ms per generation "
          f"(population {args.population}, {D} genes, no flights)")
    for loop in args.loops:
        ev = tuning.Evaluator(args.controller, loop, gains.load(args.controller, "default"),
                              workers=args.workers, fused=not args.reference)
        bench_ev = tuning.Evaluator(args.controller, loop, ev.base)
        x0 = tuning.encode(ev.base, ev.genes)
        rng = np.random.default_rng(0)
        X = x0 + 0.2 * rng.standard_normal((args.population, len(x0)))
        ev.costs(X)  # warm-up: compiles the world once
        t0 = time.perf_counter()
        for _ in range(args.generations):
            ev.costs(X)
        per_gen = (time.perf_counter() - t0) / args.generations
        bench_ev.costs(X[:ev.chunk_size])  # one chunk's world, in this process
        physics, task, _ = next(iter(bench_ev.worlds.values()))
        model, data = physics.model.ptr, mujoco.MjData(physics.model.ptr)
        # Bare stepping from the rollout's own hover state (drones in the air, held by
        # constant hover ctrl and lift): the physics cost the rollouts pay, without Python.
        data.qpos[:] = physics.data.qpos
        p = task.params
        data.ctrl[task.view.thrust_ids] = p.hover_thrust_n
        data.ctrl[task.view.drag_ids] = p.drag_ratio_m * p.hover_thrust_n
        data.xfrc_applied[task.view.body_ids, 2] = p.mass_kg * p.gravity_mps2
        mujoco.mj_forward(model, data)
        first = tuning.TESTS[ev.tests[0]]
        steps = int(round((MISSION_DURATION_S if first.mission else ev.duration) / ev.dt))
        t0 = time.perf_counter()
        mujoco.mj_step(model, data, steps)
        bare = (time.perf_counter() - t0) * int(np.ceil(args.population / ev.chunk_size))
        assert data.ncon == 0, "bare benchmark state should be contact-free"
        ev.close()
        n_drones = args.population * len(ev.tests)
        print(f"{loop:<9} {n_drones:>4} drones/generation: {per_gen:6.2f} s per generation, "
              f"{args.population / per_gen:6.0f} evaluations/s, paper budget (800 generations) "
              f"{800 * per_gen / 60:5.1f} min; bare mj_step of the same world {bare:5.2f} s "
              f"(ratio {per_gen / bare:4.1f})")


if __name__ == "__main__":
    main()
