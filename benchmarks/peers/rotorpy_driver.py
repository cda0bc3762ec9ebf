"""RotorPy driver: a team of Crazyflies under RotorPy's SE3 controller, hovering after a climb.

Runs in the peer's own virtual environment (``python benchmarks/bench_peers.py`` makes it);
the argument and output protocol is :mod:`protocol`'s. Two modes:

``sequential`` (``pip install rotorpy``)
    One ``Multirotor`` (crazyflie_params, aero on), ``SE3Control`` and ``HoverTraj`` per drone,
    all stepped in lockstep by one Python loop (a team has to advance together); each
    ``Multirotor.step`` integrates one control period with scipy's ``solve_ivp`` (RK45, RotorPy's
    default). RotorPy's IMU and motion-capture models are not run, which favours RotorPy.
``batched`` (``pip install torch==2.13.0 "rotorpy[batched]"``)
    One ``BatchedMultirotor`` + ``BatchedSE3Control`` + ``BatchedHoverTraj`` over the team, in
    torch on the CPU with one thread (as RotorPy's own batched benchmark sets it), fixed-step
    RK4 (``integrator="rk4"``, RotorPy's faster option; the default ``dopri5`` is about 2.5x
    slower here).

RotorPy steps its controller and its integrator together, so both run at ``1 / --control-dt``;
``--dt`` is not used (the integrator picks its own sub-steps within a period).
"""

from __future__ import annotations

import copy
import time

import numpy as np
from protocol import Timer, emit, parse, rate_hz
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.trajectories.hover_traj import HoverTraj
from rotorpy.vehicles.crazyflie_params import quad_params
from rotorpy.vehicles.multirotor import Multirotor

#: RotorPy's hover rotor speed of the Crazyflie (its examples' initial state), rad/s.
HOVER_RAD_S = 1788.53


def starts(n: int) -> np.ndarray:
    """Start positions on a square grid 1 m apart at z = 0, (n, 3) m."""
    side = int(np.ceil(np.sqrt(n)))
    i = np.arange(n)
    return np.column_stack([i % side, i // side, np.zeros(n)]).astype(float)


def fly_sequential(p0: np.ndarray, altitude: float, steps: int, dt: float):
    """Lockstep loop over N independent vehicles; (setup s, timed loop, final positions)."""
    t0 = time.perf_counter()
    vehicles, controllers, trajs, states = [], [], [], []
    for p in p0:
        x0 = {"x": p.copy(), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
              "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, HOVER_RAD_S)}
        vehicles.append(Multirotor(quad_params, initial_state=x0))
        controllers.append(SE3Control(quad_params))
        trajs.append(HoverTraj(x0=p + np.array([0.0, 0.0, altitude])))
        states.append(copy.deepcopy(x0))
    setup = time.perf_counter() - t0
    with Timer() as timed:
        for k in range(steps):
            t = k * dt
            for i, veh in enumerate(vehicles):
                u = controllers[i].update(t, states[i], trajs[i].update(t))
                states[i] = veh.step(states[i], u, dt)
    return setup, timed, np.array([s["x"] for s in states])


def fly_batched(p0: np.ndarray, altitude: float, steps: int, dt: float):
    """One batched vehicle over the team; (setup s, timed loop, final positions)."""
    import torch
    from rotorpy.controllers.quadrotor_control import BatchedSE3Control
    from rotorpy.trajectories.hover_traj import BatchedHoverTraj
    from rotorpy.vehicles.multirotor import BatchedMultirotor, BatchedMultirotorParams

    torch.set_num_threads(1)
    dev = torch.device("cpu")
    n = len(p0)
    t0 = time.perf_counter()
    x0 = {"x": torch.tensor(p0, device=dev).double(),
          "v": torch.zeros(n, 3, device=dev).double(),
          "q": torch.tensor([0.0, 0.0, 0.0, 1.0], device=dev).repeat(n, 1).double(),
          "w": torch.zeros(n, 3, device=dev).double(),
          "wind": torch.zeros(n, 3, device=dev).double(),
          "rotor_speeds": torch.full((n, 4), HOVER_RAD_S, device=dev).double()}
    params = BatchedMultirotorParams([dict(quad_params) for _ in range(n)], n, dev)
    vehicle = BatchedMultirotor(params, n, x0, device=dev, integrator="rk4")
    controller = BatchedSE3Control(params, n, device=dev)
    traj = BatchedHoverTraj(n, x0=p0 + np.array([0.0, 0.0, altitude]), device=dev)
    state = {k: v.clone() for k, v in x0.items()}
    setup = time.perf_counter() - t0
    with Timer() as timed:
        for k in range(steps):
            t = k * dt
            state = vehicle.step(state, controller.update(t, state, traj.update(t)), dt)
    return setup, timed, state["x"].cpu().numpy()


def main() -> None:
    args = parse(__doc__.splitlines()[0], modes=("sequential", "batched"))
    hz = rate_hz(args.control_dt, "--control-dt")
    dt = 1.0 / hz
    steps = round(args.duration * hz)
    p0 = starts(args.n)
    fly = fly_sequential if args.mode == "sequential" else fly_batched
    setup, timed, p_end = fly(p0, args.altitude, steps, dt)
    if args.mode == "sequential":
        flies = (f"Crazyflie (crazyflie_params), SE3Control, {hz} Hz control = integration "
                 "period, scipy RK45 per period, one Python object per drone (not vectorised)")
    else:
        flies = (f"Crazyflie (crazyflie_params), BatchedSE3Control, {hz} Hz control = "
                 "integration period, RK4, torch CPU 1 thread (vectorised over the team)")
    emit("rotorpy", n=args.n, sim_s=steps * dt, timed=timed, setup_s=setup, compile_s=None,
         z_err_m=float(np.max(np.abs(p_end[:, 2] - p0[:, 2] - args.altitude))),
         xy_drift_m=float(np.max(np.hypot(*(p_end[:, :2] - p0[:, :2]).T))), flies=flies)


if __name__ == "__main__":
    main()
