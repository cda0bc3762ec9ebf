"""Full-loop benchmark: real-time factors of the whole control loop against bare mj_step.

Flies the ``free`` mission (take-off, a straight leg, turns) in a wedge for N = 1, 10, 100
drones and, in the same process and on the very model the simulation compiled, times bare
``mujoco.mj_step`` (drones held in hover by constant ctrl and xfrc_applied, no Python in the
loop). Prints, per team size: the build time, the full-loop and bare real-time factors and their
ratio, and where one control step's wall time goes:

    physics    Physics.step in the loop (mjquad's LeanPhysics: dm_control's legacy step with
               its invalid-state check, in about 1 us of Python): MuJoCo's stepping, slower
               than bare mj_step because the loop's Python evicts MuJoCo's data from the
               caches between steps
    substep    the per-physics-step work of the task: thrust, aerodynamics, ctrl/xfrc, motor lag
    control    sensors (measure and observe), controller and mixer
    guidance   the reference source: radio, leader-follower, formation, avoidance
    logging    the per-step sample log
    other      composer's own step (observables, hooks), checks, contacts
and the floor under the task: composer's step with the task's hooks replaced by no-ops,
without and with MuJoCo stepping the team in flight (what no task can go below);
and, with ``--record``, the cost of recording: the same flight run the way ``mjquad simulate``
runs it (streamed metrics, decimated trajectory), once without and once with the ``.rrd``
written as it goes, and the ratio of their wall times.

Usage:
    python benchmarks/bench_loop.py [--sizes 1 10 100] [--duration 30] [--dt 0.005]
        [--control-dt 0.01] [--guidance-dt 0] [--record] [--reference] [--repeats 1]

``--repeats K`` flies each size K times and reports the fastest flight (its bare rate and
phase split with it): the one least disturbed by other work on the machine.

Measured numbers belong in the README; nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import mujoco
import numpy as np

from mjquad import sim
from mjquad.io import scenario
from mjquad.io.log import TrajectoryLog
from mjquad.io.stream import StreamConfig
from mjquad.physics.mixer import Mixer
from mjquad.team.reference import ReferenceSource, WrappedReference

PHASES = ("physics", "substep", "control", "guidance", "logging", "other")


class Timers:
    """Accumulated wall time per phase, s."""

    def __init__(self) -> None:
        self.s: dict[str, float] = defaultdict(float)

    def wrap(self, phase: str, fn):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.s[phase] += time.perf_counter() - t0
        return timed


class TimedReference(WrappedReference):
    """Delegates every role method to the real reference source, timing the per-step ones."""

    def __init__(self, inner: ReferenceSource, timers: Timers) -> None:
        super().__init__(inner)
        self.call = timers.wrap("guidance", inner.__call__)
        self.sense = timers.wrap("guidance", inner.sense)
        self.telemetry = timers.wrap("guidance", inner.telemetry)

    def __call__(self, t_s, state, active):
        return self.call(t_s, state, active)


def scenario_for(n: int, duration_s: float, dt: float, control_dt: float,
                 guidance_dt: float) -> scenario.Scenario:
    """The ``free`` mission for a wedge of ``n``, at the given rates."""
    base = scenario.load("free")
    return dataclasses.replace(
        base, duration_s=duration_s,
        team=dataclasses.replace(base.team, size=n, formation="wedge"),
        physics=dataclasses.replace(base.physics, timestep_s=dt, control_timestep_s=control_dt,
                                    guidance_timestep_s=guidance_dt))


def bare_rate(model: mujoco.MjModel, task, steps: int) -> float:
    """Real-time factor of bare mj_step on ``model``, drones hovering at 10 m."""
    data = mujoco.MjData(model)
    p, view = task.params, task.view
    data.qpos[view.qpos_idx[:, 2]] = 10.0
    data.ctrl[view.thrust_ids] = p.hover_thrust_n
    data.ctrl[view.drag_ids] = p.drag_ratio_m * p.hover_thrust_n
    data.xfrc_applied[view.body_ids, 2] = p.mass_kg * p.gravity_mps2
    mujoco.mj_forward(model, data)
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, steps)
    return steps * model.opt.timestep / (time.perf_counter() - t0)


def streamed_walls(sc: scenario.Scenario, repeats: int = 2) -> tuple[float, float]:
    """Wall time of the flight as ``mjquad simulate`` runs it (streamed), without and with
    the ``.rrd`` written as it goes (reset and writing included, build excluded), s: the
    fastest of ``repeats`` alternating runs of each (the first run in a process also loads
    what the streamed path compiles)."""
    walls: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(repeats):
        for record in (False, True):
            built = sim.build(sc)
            with tempfile.TemporaryDirectory() as tmp:
                cfg = StreamConfig(rrd_path=Path(tmp) / "run.rrd" if record else None)
                t0 = time.perf_counter()
                sim.execute(built, stream=cfg)
                walls[record].append(time.perf_counter() - t0)
    return min(walls[False]), min(walls[True])


def run_one(n: int, args) -> dict:
    sc = scenario_for(n, args.duration, args.dt, args.control_dt, args.guidance_dt)
    t0 = time.perf_counter()
    built = sim.build(sc)
    build_s = time.perf_counter() - t0
    task = built.task
    timers = Timers()
    # Instrument the public seams of the loop (instance attributes shadow the methods).
    ref = TimedReference(built.parts.reference, timers)
    ctrl = built.parts.controller
    ctrl.compute = timers.wrap("control", ctrl.compute)
    task.set_episode(reference=ref)
    compiled = not args.reference
    task.fused = compiled
    ctrl.compiled = compiled
    task.before_substep = timers.wrap("substep", task.before_substep)
    physics = built.env.physics
    physics.step = timers.wrap("physics", physics.step)
    mix = Mixer.speeds_from_u  # the task makes its mixer at reset: time the method

    def timed_mix(mixer, *a, **kw):
        mixer.compiled = compiled
        return mix(mixer, *a, **kw)

    Mixer.speeds_from_u = timers.wrap("control", timed_mix)

    def timed_log(k: int) -> TrajectoryLog:
        log = TrajectoryLog(k)
        log.append = timers.wrap("logging", log.append)
        return log

    task.log_factory = timed_log
    sensors = built.parts.sensors
    sensors.compiled = compiled
    sensors.measure = timers.wrap("control", sensors.measure)
    sensors.observe = timers.wrap("control", sensors.observe)
    try:
        result = sim.execute(built)
    finally:
        Mixer.speeds_from_u = mix
    wall = result.wall_time_s
    model = built.env.physics.model.ptr
    bare = bare_rate(model, task, min(result.physics_steps, 20000))
    rec = streamed_walls(sc) if args.record else None
    phases = {k: timers.s[k] for k in PHASES[:-1]}
    phases["other"] = wall - sum(phases.values())
    return {"n": n, "status": result.status, "build_s": build_s,
            "kernel_s": task.kernel_load_s, "rtf": result.sim_time_s / wall,
            "bare": bare, "phases": phases, "wall": wall, "rec": rec,
            "steps": result.physics_steps}


def composer_floor(sc: scenario.Scenario, steps: int = 1000) -> tuple[float, float]:
    """What a control step costs before any of the task's work, us: composer's
    ``Environment.step`` with the task's three per-step hooks replaced by no-ops, (a) with the
    physics step a no-op too, (b) with MuJoCo stepping the team in flight (lifted to 5 km and
    falling freely: no contacts, as in the mission's flight). No task can make a control step
    cheaper than (b)."""
    built = sim.build(sc)
    env, task = built.env, built.task
    env.reset()
    physics = env.physics
    data = physics.data.ptr
    data.qpos[task.view.qpos_idx[:, 2]] = 5000.0
    mujoco.mj_forward(physics.model.ptr, data)

    def noop(*args, **kwargs) -> None:
        return None

    task.before_step = task.after_step = task.before_substep = noop  # instance attributes
    action = np.zeros(0)
    out = []
    for stub_physics in (True, False):
        step = physics.step
        if stub_physics:
            physics.step = noop
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(action)
        out.append(1e6 * (time.perf_counter() - t0) / steps)
        physics.step = step
    return out[0], out[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100])
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run")
    ap.add_argument("--dt", type=float, default=0.005, help="physics timestep, s")
    ap.add_argument("--control-dt", type=float, default=0.01, help="control period, s")
    ap.add_argument("--guidance-dt", type=float, default=0.0,
                    help="guidance period, s (0: every control step)")
    ap.add_argument("--record", action="store_true",
                    help="also time the streamed run without and with the .rrd")
    ap.add_argument("--reference", action="store_true",
                    help="the numpy reference paths (substep, controller, mixer, sensors) "
                         "instead of the compiled kernels")
    ap.add_argument("--repeats", type=int, default=1,
                    help="flights per size; the fastest is reported (default 1)")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error(f"--repeats = {args.repeats}: must be >= 1")
    print(f"free mission in a wedge, {args.duration:g} s simulated, physics {args.dt} s, "
          f"control {args.control_dt} s, guidance {args.guidance_dt or args.control_dt} s, "
          f"{'numpy reference paths' if args.reference else 'compiled kernels'}")
    print(f"{'N':>4} {'build s':>8} {'loop x RT':>10} {'bare x RT':>10} {'ratio':>6}  "
          + " ".join(f"{p:>9}" for p in PHASES) + "   (% of the loop's wall time)")
    for n in args.sizes:
        r = min((run_one(n, args) for _ in range(args.repeats)), key=lambda x: x["wall"])
        share = " ".join(f"{100 * r['phases'][p] / r['wall']:>8.1f}%" for p in PHASES)
        print(f"{n:>4} {r['build_s']:>8.2f} {r['rtf']:>10.1f} {r['bare']:>10.1f} "
              f"{r['bare'] / r['rtf']:>6.1f}  {share}   [{r['status']}]")
        per_step_us = 1e6 * r["wall"] / (r["steps"] * args.dt / args.control_dt)
        bare_share = 100 * args.duration / r["bare"] / r["wall"]
        line = (f"     {per_step_us:.0f} us per control step; the same steps at bare mj_step "
                f"speed: {bare_share:.1f} % of the loop")
        if r["kernel_s"] and not args.reference:
            line += (f"; build includes {r['kernel_s']:.2f} s to compile or load the fused "
                     "kernel (first process on a machine: compile; later: numba's cache)")
        if r["rec"] is not None:
            off, on = r["rec"]
            line += (f"; simulate-style run {off:.2f} s without the recording, {on:.2f} s "
                     f"with it (+{100 * (on / off - 1):.0f} %, {args.duration / on:.1f}x RT)")
        print(line)
        alone, flying = composer_floor(scenario_for(n, args.duration, args.dt, args.control_dt,
                                                    args.guidance_dt))
        cdt = args.control_dt
        print(f"     floor under the task: composer's step alone {alone:.1f} us, with the "
              f"physics in flight {flying:.1f} us per control step (at most "
              f"{cdt / (flying * 1e-6):.0f}x real time); the hooks take the other "
              f"{max(per_step_us - flying, 0.0):.0f} us")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
