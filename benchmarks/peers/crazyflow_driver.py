"""crazyflow driver: a team of Crazyflies under crazyflow's Mellinger controller, in JAX on CPU.

Runs in the peer's own virtual environment (``python benchmarks/bench_peers.py`` makes it);
the argument and output protocol is :mod:`protocol`'s. One ``Sim`` world holds the team
(``n_worlds=1, n_drones=N``, drones on crazyflow's own 1 m grid), with its defaults otherwise:
the ``cf21B_500`` Crazyflie, ``first_principles`` dynamics, explicit Euler at ``1 / --dt``
(float32). The ``state`` control mode runs all three stages of crazyflow's Mellinger
controller (position, attitude, force/torque to rotor speeds) at ``1 / --control-dt``, as
mjquad runs its whole controller and mixer (crazyflow's defaults: position 100 Hz, the others
500 Hz).

Modes:

``loop``
    Each control period the driver stages the same setpoint (``sim.state_control``) and calls
    ``sim.step(freq // state_freq)``: the loop a gym environment or a team's guidance runs,
    back in Python between periods (the driver does not read the state back, which such a
    loop would, at some extra cost). The first period traces and compiles the
    jitted step: it is timed on its own (``compile_s``) and left out of the timed loop, which
    ends with ``jax.block_until_ready``.
``fused``
    The whole flight is one ``sim.step(n)`` call (one ``lax.scan`` under ``jit``), flown twice
    from the same reset; the second is timed. Nothing outside the simulator can act between
    control periods, so this is crazyflow's ceiling, not a closed loop with host-side guidance.
"""

from __future__ import annotations

import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from crazyflow.control import Control
from crazyflow.sim import Sim
from protocol import Timer, emit, parse, rate_hz


def fly_loop(sim: Sim, cmd: jax.Array, k: int, steps: int,
             state_freq: int) -> tuple[float, Timer, float]:
    """A host loop over control periods; (simulated s, timed loop, compile s).

    The first period traces and compiles the step; it is timed alone and not in the loop.
    """
    t0 = time.perf_counter()
    sim.state_control(cmd)
    sim.step(k)
    jax.block_until_ready(sim.data)
    compile_s = time.perf_counter() - t0
    with Timer() as timed:
        for _ in range(steps - 1):
            sim.state_control(cmd)
            sim.step(k)
        jax.block_until_ready(sim.data)
    return (steps - 1) / state_freq, timed, compile_s


def fly_fused(sim: Sim, cmd: jax.Array, k: int, steps: int,
              state_freq: int) -> tuple[float, Timer, float]:
    """The whole flight as one jitted call; (simulated s, timed flight, compile s).

    Flown twice from the same reset: the second flight is timed, and the compile time is the
    first flight's wall time less the second's.
    """
    flights = []
    for _ in range(2):
        sim.reset()
        jax.block_until_ready(sim.data)
        with Timer() as timed:
            sim.state_control(cmd)
            sim.step(k * steps)
            jax.block_until_ready(sim.data)
        flights.append(timed)
    return steps / state_freq, flights[1], flights[0].wall_s - flights[1].wall_s


def main() -> None:
    args = parse(__doc__.splitlines()[0], modes=("loop", "fused"))
    freq = rate_hz(args.dt, "--dt")
    state_freq = rate_hz(args.control_dt, "--control-dt")
    if freq % state_freq:
        raise SystemExit(f"--control-dt {args.control_dt} is not a whole number of --dt")
    k = freq // state_freq
    steps = round(args.duration * state_freq)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # model-building warnings of its scene XML
        sim = Sim(n_worlds=1, n_drones=args.n, control=Control.state, freq=freq,
                  state_freq=state_freq, attitude_freq=state_freq,
                  force_torque_freq=state_freq)
    sim.reset()
    p0 = np.asarray(sim.data.states.pos)[0]
    cmd = np.zeros((1, args.n, 16))  # pos, vel, acc, quat (x, y, z, w), body rates
    cmd[0, :, :3] = p0 + np.array([0.0, 0.0, args.altitude])
    cmd[0, :, 12] = 1.0
    cmd = jnp.asarray(cmd, dtype=jnp.float32)
    jax.block_until_ready(sim.data)
    setup = time.perf_counter() - t0
    if args.mode == "loop":
        sim_s, timed, compile_s = fly_loop(sim, cmd, k, steps, state_freq)
    else:
        sim_s, timed, compile_s = fly_fused(sim, cmd, k, steps, state_freq)
    p_end = np.asarray(sim.data.states.pos)[0]
    how = ("one sim.step call per control period" if args.mode == "loop"
           else "the whole flight in one sim.step call")
    flies = (f"Crazyflie cf21B_500, first_principles dynamics (with rotor dynamics), Mellinger "
             f"(position, attitude, force/torque) {state_freq} Hz, explicit Euler {freq} Hz, "
             f"float32, JAX on CPU, one world of N (vectorised), {how}")
    emit("crazyflow", n=args.n, sim_s=sim_s, timed=timed, setup_s=setup,
         compile_s=compile_s,
         z_err_m=float(np.max(np.abs(p_end[:, 2] - p0[:, 2] - args.altitude))),
         xy_drift_m=float(np.max(np.hypot(*(p_end[:, :2] - p0[:, :2]).T))), flies=flies)


if __name__ == "__main__":
    main()
