"""Fused per-physics-step kernel for the whole team, compiled with numba.

One call does what :meth:`mjquad.task.TeamTask.apply_rotor_forces` and
:meth:`mjquad.physics.rotor.RotorBank.advance` do with numpy, component by component (that
numpy code stays the reference implementation; a test requires the same outputs to 1e-12 on
random states): rotor thrust from the polynomial at the lagged speeds, the ground-effect
factor, the thrust clip, the actuator ctrl (thrust and drag torque), the lift, the body drag on
the air-relative velocity and the rotors' gyroscopic and reaction torques in the body frame,
rotated to the world into ``xfrc_applied``, and the exact first-order motor lag. It reads and
writes MuJoCo's arrays in place through the team's index maps, so no (N, ...) temporaries are
made per step.

It serves the standard components (:class:`~mjquad.physics.aero.GroundEffect`,
:class:`~mjquad.physics.aero.BodyDrag`, :class:`~mjquad.physics.aero.RotorInertia`, each on or
off); :func:`plan` returns None for any other component, and the task then runs the reference
path. Compiled with ``cache=True``: the first run on a machine pays the compile (measured in
``benchmarks/bench_loop.py``), later processes load it from numba's cache.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from mjquad.physics.aero import AeroComponent, BodyDrag, GroundEffect, RotorInertia
from mjquad.physics.vehicle import VehicleParams


@dataclass(frozen=True)
class SubstepPlan:
    """Constants of the fused kernel for one team.

    Attributes:
        poly: Thrust polynomial (c0..c3), N / RPM**k.
        thrust_max_n: Thrust clip, N.
        drag_ratio_m: Drag torque per thrust, m.
        force_dir_B: Body force per unit thrust ctrl, (4, 3) (zeros without linear
            transmission: the site actuators then apply the lift themselves).
        ground_k: (R / 4)^2 of the ground effect, m^2, or 0 when it is off.
        ground_z_min_m: Clamp height of the ground effect, m.
        drag_coef: 1/2 rho (C A) per body axis, (3,), zeros when body drag is off.
        axis_spin: Jr s_i a_i per RPM, (4, 3), zeros when rotor inertia is off.
        inv_tau: 1 / motor time constant, 1/s.
        alpha: exp(-dt / tau) of the motor lag over one physics step.
    """

    poly: np.ndarray
    thrust_max_n: float
    drag_ratio_m: float
    force_dir_B: np.ndarray
    ground_k: float
    ground_z_min_m: float
    drag_coef: np.ndarray
    axis_spin: np.ndarray
    inv_tau: float
    alpha: float


def plan(params: VehicleParams, aero: tuple[AeroComponent, ...], force_dir_B: np.ndarray,
         linear: bool, physics_timestep_s: float) -> SubstepPlan | None:
    """The kernel's constants, or None if a component is not one the kernel implements."""
    known = {GroundEffect: [], BodyDrag: [], RotorInertia: []}
    for comp in aero:
        if type(comp) not in known:
            return None
        known[type(comp)].append(comp)
    if any(len(v) > 1 for v in known.values()):
        return None
    ge, drag, inertia = (v[0] if v else None for v in known.values())
    return SubstepPlan(
        poly=np.asarray(params.thrust_poly, dtype=float),
        thrust_max_n=float(params.thrust_max_n),
        drag_ratio_m=float(params.drag_ratio_m),
        force_dir_B=(np.asarray(force_dir_B, dtype=float) if linear else np.zeros((4, 3))),
        ground_k=0.0 if ge is None else float((ge.radius_m / 4.0) ** 2),
        ground_z_min_m=0.0 if ge is None else float(ge.z_min_m),
        drag_coef=np.zeros(3) if drag is None else np.asarray(drag.coef, dtype=float),
        axis_spin=np.zeros((4, 3)) if inertia is None else np.asarray(inertia.axis_spin, float),
        inv_tau=1.0 / params.motor_time_constant_s,
        alpha=float(np.exp(-physics_timestep_s / params.motor_time_constant_s)),
    )


@numba.njit(cache=True, nogil=True, fastmath=False)
def substep(xmat, qvel, site_xpos, ctrl, xfrc, body_ids, qvel_idx, site_ids, thrust_ids,
            drag_ids, speed, cmd, wind_W, poly, thrust_max, drag_ratio, force_dir_B, ground_k,
            ground_z_min, drag_coef, axis_spin, inv_tau, alpha, thrust_out, drag_out):
    """One physics step's rotor forces for N drones, then the motor lag; returns the number
    of rotor thrusts clipped to ``thrust_max``.

    Args:
        xmat, qvel, site_xpos, ctrl, xfrc: MuJoCo's ``data`` arrays (written in place: ctrl
            and xfrc_applied).
        body_ids (N,), qvel_idx (N, 6), site_ids (N, 4), thrust_ids (N, 4), drag_ids (N, 4):
            The team's index maps.
        speed (N, 4), cmd (N, 4): Rotor speeds and held commands, RPM; ``speed`` advances.
        wind_W (N, 3): Wind velocity at each drone, m/s.
        poly ... alpha: :class:`SubstepPlan`'s fields.
        thrust_out (N, 4): Receives the thrusts applied, N.
        drag_out (N, 3): Receives the body drag force, body frame, N.
    """
    n = speed.shape[0]
    c0, c1, c2, c3 = poly[0], poly[1], poly[2], poly[3]
    clipped = 0
    R = np.empty((3, 3))
    F = np.empty(3)
    tau = np.empty(3)
    h = np.empty(3)
    for i in range(n):
        b = body_ids[i]
        for r in range(3):
            for c in range(3):
                R[r, c] = xmat[b, 3 * r + c]
        F[:] = 0.0
        tau[:] = 0.0
        h[:] = 0.0
        for k in range(4):
            w = speed[i, k]
            if c0 == 0.0 and c1 == 0.0:
                t = w * w * (c3 * w + c2)
            else:
                t = ((c3 * w + c2) * w + c1) * w + c0
            if ground_k > 0.0:
                z = site_xpos[site_ids[i, k], 2]
                if z < ground_z_min:
                    z = ground_z_min
                t *= 1.0 / (1.0 - ground_k / (z * z))
            if t > thrust_max:
                t = thrust_max
                clipped += 1
            thrust_out[i, k] = t
            ctrl[thrust_ids[i, k]] = t
            ctrl[drag_ids[i, k]] = drag_ratio * t
            rate = (cmd[i, k] - w) * inv_tau
            for j in range(3):
                F[j] += t * force_dir_B[k, j]
                h[j] += w * axis_spin[k, j]
                tau[j] -= rate * axis_spin[k, j]
        # Body drag on the air-relative velocity, in body axes: v_B = R^T (v - wind).
        for j in range(3):
            v_B = 0.0
            for r in range(3):
                v_B += (qvel[qvel_idx[i, r]] - wind_W[i, r]) * R[r, j]
            d = -drag_coef[j] * v_B * abs(v_B)
            drag_out[i, j] = d
            F[j] += d
        # Gyroscopic torque: tau -= w_B x h.
        wx, wy, wz = qvel[qvel_idx[i, 3]], qvel[qvel_idx[i, 4]], qvel[qvel_idx[i, 5]]
        tau[0] -= wy * h[2] - wz * h[1]
        tau[1] -= wz * h[0] - wx * h[2]
        tau[2] -= wx * h[1] - wy * h[0]
        for r in range(3):
            fw = 0.0
            tw = 0.0
            for c in range(3):
                fw += R[r, c] * F[c]
                tw += R[r, c] * tau[c]
            xfrc[b, r] = fw
            xfrc[b, 3 + r] = tw
        for k in range(4):
            speed[i, k] = (speed[i, k] - cmd[i, k]) * alpha + cmd[i, k]
    return clipped


def warm_up() -> float:
    """Compiles the kernel, or loads it from numba's cache, with a one-drone call on dummy
    arrays; returns the seconds it took (0 when already loaded in this process). The builder
    calls it, so that the stepping loop never pays the compile."""
    if substep.signatures:
        return 0.0
    import time

    t0 = time.perf_counter()
    z = np.zeros
    substep(z((1, 9)), z(6), z((4, 3)), z(8), z((1, 6)), z(1, np.int64),
            np.arange(6, dtype=np.int64)[None], np.arange(4, dtype=np.int64)[None],
            np.arange(4, dtype=np.int64)[None], np.arange(4, 8, dtype=np.int64)[None],
            z((1, 4)), z((1, 4)), z((1, 3)), z(4), 1.0, 0.0, z((4, 3)), 0.0, 0.0, z(3),
            z((4, 3)), 1.0, 1.0, z((1, 4)), z((1, 3)))
    return time.perf_counter() - t0
