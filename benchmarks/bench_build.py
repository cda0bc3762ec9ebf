"""World-building benchmark: from ``sim.build(scenario)`` to a reset Environment ready to step.

For each team size (the ``free`` mission in a wedge, 5 ms physics / 10 ms control) it times one
real ``sim.build`` split into its phases, then the first ``env.reset()``:

    arena      TeamArena: floor, obstacles and the N vehicle entities copied and attached
    probe      the vehicle parameters, hull and landed height (one vehicle compiled alone;
               cached per process, so only the first build of a process pays it)
    parts      route, formation, controller, aerodynamics, sensors and the task
    compile    the composer Environment: the world's MJCF written out as XML and compiled
    reset      the first env.reset() (TeamView, episode hooks, mj_forward)

and, for comparison in the same run, bare ``mujoco.MjModel.from_xml_string`` of the very XML
the environment compiled (what MuJoCo alone needs), and the arena built the plain way (the
vehicle file parsed once per drone, ``cached_vehicle=False``). The first line is a cold build
in a fresh process (the vehicle file parsed, the probe compiled); the table is the minimum
over ``--repeats`` warm builds.

Usage:
    python benchmarks/bench_build.py [--sizes 1 10 100 300 1000] [--repeats 3] [--no-plain]

Measured numbers belong in the README; nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable
from contextlib import contextmanager

import mujoco

from mjquad import sim
from mjquad.io import scenario
from mjquad.physics.arena import TeamArena

PHASES = ("arena", "probe", "parts", "compile", "reset")


def scenario_for(n: int) -> scenario.Scenario:
    """The ``free`` mission for a wedge of ``n`` at the default rates, 1 s long."""
    base = scenario.load("free")
    return dataclasses.replace(
        base, duration_s=1.0, team=dataclasses.replace(base.team, size=n, formation="wedge"),
        physics=dataclasses.replace(base.physics, timestep_s=0.005, control_timestep_s=0.01))


@contextmanager
def _timed(names: dict[str, str], spent: dict[str, float]):
    """Wraps the named attributes of :mod:`mjquad.sim` so that their time is added up (a call
    made inside another timed call, such as the probe's own arena, counts for the outer one)."""
    saved = {attr: getattr(sim, attr) for attr in names}
    running: list[str] = []

    def wrap(attr: str, fn: Callable) -> Callable:
        def timed(*args, **kwargs):
            if running:
                return fn(*args, **kwargs)
            running.append(attr)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[names[attr]] += time.perf_counter() - t0
                running.pop()
        return timed

    try:
        for attr, fn in saved.items():
            setattr(sim, attr, wrap(attr, fn))
        yield
    finally:
        for attr, fn in saved.items():
            setattr(sim, attr, fn)


def timed_build(sc: scenario.Scenario) -> tuple[dict[str, float], sim.Built]:
    """One sim.build and first reset, with the wall time of each phase, s."""
    spent = dict.fromkeys(PHASES, 0.0)
    names = {"TeamArena": "arena", "vehicle_probe": "probe",
             "CompiledOnceEnvironment": "compile"}
    t0 = time.perf_counter()
    with _timed(names, spent):
        built = sim.build(sc)
    total = time.perf_counter() - t0
    spent["parts"] = total - spent["arena"] - spent["probe"] - spent["compile"]
    t0 = time.perf_counter()
    built.env.reset()
    spent["reset"] = time.perf_counter() - t0
    return spent, built


def bare_compile_s(built: sim.Built, repeats: int) -> float:
    """Best time of MuJoCo alone compiling the XML of the built world, s."""
    root = built.arena.mjcf_model
    xml, assets = root.to_xml_string(), root.get_assets()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        mujoco.MjModel.from_xml_string(xml, assets)
        best = min(best, time.perf_counter() - t0)
    return best


def plain_arena_s(sc: scenario.Scenario) -> float:
    """Time to build the same arena parsing the vehicle file once per drone, s."""
    t0 = time.perf_counter()
    TeamArena(n_drones=sc.team.size, physics_timestep_s=sc.physics.timestep_s,
              obstacles=sc.obstacles, integrator=sc.physics.integrator, cached_vehicle=False)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100, 300, 1000])
    ap.add_argument("--repeats", type=int, default=3,
                    help="warm builds per size (the minimum is shown); 1 above 300 drones")
    ap.add_argument("--no-plain", action="store_true",
                    help="skip the plain (parse per drone) arena for comparison")
    args = ap.parse_args(argv)

    cold, _ = timed_build(scenario_for(1))
    print(f"cold first build, 1 drone: {sum(cold.values()):.3f} s "
          f"(arena {cold['arena']:.3f}, probe {cold['probe']:.3f} s)")
    head = (f"{'N':>5} {'total s':>8} " + " ".join(f"{p:>8}" for p in PHASES)
            + f" {'ms/drone':>8} {'bare s':>7} {'comp/bare':>9}")
    if not args.no_plain:
        head += f" {'plain arena s':>13} {'plain/fast':>10}"
    print(head)
    for n in args.sizes:
        sc = scenario_for(n)
        repeats = args.repeats if n <= 300 else 1
        best: dict[str, float] = {}
        built = None
        for _ in range(max(repeats, 1)):
            spent, built = timed_build(sc)
            if not best or sum(spent.values()) < sum(best.values()):
                best = spent
        total = sum(best.values())
        bare = bare_compile_s(built, max(repeats, 1))
        line = (f"{n:>5} {total:>8.3f} " + " ".join(f"{best[p]:>8.3f}" for p in PHASES)
                + f" {1e3 * total / n:>8.2f} {bare:>7.3f} {best['compile'] / bare:>9.1f}")
        if not args.no_plain:
            plain = min(plain_arena_s(sc) for _ in range(1 if n > 100 else max(repeats, 1)))
            line += f" {plain:>13.3f} {plain / best['arena']:>10.1f}"
        print(line, flush=True)
        del built


if __name__ == "__main__":
    main()
