"""Steps per second of the learning environments: 1 world, and 16 worlds on the vector API
(in turn, and in threads). Prints a table; asserts nothing.

    python benchmarks/bench_envs.py [--scenario hover] [--action rpm] [--steps 2000]

"1 world" rows compare the Gymnasium env with the World under it and with the scenario's
own closed loop (``sim.execute``: its controller, no agent), so the cost of each layer shows.
"16 worlds" rows step a ``SyncVectorEnv`` (one thread), a ``ThreadVectorEnv`` (2 and 16
threads) and, for reference, Gymnasium's ``AsyncVectorEnv`` (one process per world) with the
same worlds. env-steps/s counts one control step of one world; each figure
is the best of ``--repeats`` runs. Actions are near hover (+-2 % of the box, random).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

os.environ.setdefault("MUJOCO_GL", "disable")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from mjquad import sim  # noqa: E402
from mjquad.envs.gym_env import MjquadEnv  # noqa: E402
from mjquad.envs.vector import ThreadVectorEnv  # noqa: E402
from mjquad.envs.world import World  # noqa: E402
from mjquad.io import scenario  # noqa: E402


def _env_kwargs(args) -> dict:
    return {"action": args.action, "start": "air", "duration_s": 1e6}


def _actions(env: MjquadEnv, steps: int, seed: int, worlds: int | None = None) -> np.ndarray:
    """Normalised actions near hover (U1 = m g, rotors at hover speed), +-2 % of the box."""
    w = env.world
    p = w.params
    hover = {"rpm": np.full(4, 2757.6),
             "u": np.array([p.mass_kg * p.gravity_mps2, 0.0, 0.0, 0.0]),
             "thrust_rates": np.array([p.mass_kg * p.gravity_mps2, 0.0, 0.0, 0.0])}[w.mode.name]
    base = np.tile(w.mode.to_normalized(hover), w.n)
    shape = (steps, base.size) if worlds is None else (steps, worlds, base.size)
    return base + np.random.default_rng(seed).uniform(-0.02, 0.02, shape)


def _best(fn, repeats: int) -> float:
    """The best rate of ``repeats`` runs (the machine is shared: the best is the least
    disturbed)."""
    return max(fn() for _ in range(repeats))


def bench_single(args) -> list[tuple[str, float]]:
    rows = []
    env = MjquadEnv(args.scenario, **_env_kwargs(args))
    actions = _actions(env, args.steps, 0)

    def gym_rate() -> float:
        env.reset(seed=0)
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        return args.steps / (time.perf_counter() - t0)

    rows.append(("1 world: gymnasium env", _best(gym_rate, args.repeats)))
    for label, record in (("1 world: World.step (no Gymnasium layer)", False),
                          ("1 world: World.step, record=True", True)):
        world = World(args.scenario, **_env_kwargs(args), record=record)
        phys = world.mode.to_physical(actions.reshape(args.steps, world.n, 4))

        def world_rate(world=world, phys=phys) -> float:
            world.reset(0)
            t0 = time.perf_counter()
            for a in phys:
                if world.step(a).status != "running":
                    world.reset(0)
            return args.steps / (time.perf_counter() - t0)

        rows.append((label, _best(world_rate, args.repeats)))
    sc = dataclasses.replace(scenario.load(args.scenario), duration_s=args.steps * 0.01)
    built = sim.build(sc)

    def sim_rate() -> float:
        t0 = time.perf_counter()
        res = sim.execute(built)
        return len(res.trajectory.t_s) / (time.perf_counter() - t0)

    rows.append((f"1 world: sim.execute ({sc.controller.type} controller, no agent)",
                 _best(sim_rate, args.repeats)))
    return rows


def bench_vector(args, n_worlds: int) -> list[tuple[str, float]]:
    rows = []
    steps = max(50, args.steps // n_worlds)
    probe = MjquadEnv(args.scenario, **_env_kwargs(args))
    actions = _actions(probe, steps, 1, n_worlds)
    for label, threads in (("sync vector env (1 thread)", None), ("threads = 2", 2),
                           (f"threads = {n_worlds}", n_worlds),
                           (f"async vector env ({n_worlds} processes)", "async")):
        fns = [lambda i=i: MjquadEnv(args.scenario, seed=i, **_env_kwargs(args))
               for i in range(n_worlds)]
        if threads is None:
            vec = gym.vector.SyncVectorEnv(fns)
        elif threads == "async":
            vec = gym.vector.AsyncVectorEnv(fns)
        else:
            vec = ThreadVectorEnv(fns, threads=threads)

        def rate(vec=vec, actions=actions) -> float:
            vec.reset(seed=0)
            t0 = time.perf_counter()
            for a in actions:
                vec.step(a)
            return steps * n_worlds / (time.perf_counter() - t0)

        rows.append((f"{n_worlds} worlds: {label}", _best(rate, args.repeats)))
        vec.close()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="hover")
    ap.add_argument("--action", default="rpm", choices=["rpm", "thrust_rates", "u"])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--worlds", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    args = ap.parse_args()
    print(f"scenario {args.scenario}, action {args.action}, {os.cpu_count()} CPUs; "
          f"one env-step = one control step of one world")
    dt = World(args.scenario, duration_s=1.0).control_dt_s
    rows = bench_single(args) + bench_vector(args, args.worlds)
    width = max(len(r[0]) for r in rows)
    print(f"{'':{width}}  env-steps/s  world-sim-s/wall-s")
    for name, rate in rows:
        print(f"{name:{width}}  {rate:11.0f}  {rate * dt:18.1f}")


if __name__ == "__main__":
    main()
