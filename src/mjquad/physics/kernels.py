"""Fused per-physics-step kernel for the whole team, compiled with numba.

One call does what :meth:`mjquad.task.TeamTask.apply_rotor_forces` and
:meth:`mjquad.physics.rotor.RotorBank.advance` do with numpy, component by component (that
numpy code stays the reference implementation; a test requires the same outputs to 1e-12 on
random states): rotor thrust from the polynomial at the lagged speeds, the blade-element
momentum loads on each hub's air-relative velocity (:mod:`mjquad.physics.bem`: inflow solved by
the same bracketed Newton steps), the ground-effect factor, the thrust clip, the actuator ctrl
(thrust and drag torque), the lift, the body drag on the air-relative velocity, the hub forces
and rolling moments, and the rotors' gyroscopic and reaction torques in the body frame, rotated
to the world into ``xfrc_applied``, and the exact first-order motor lag. It reads and writes
MuJoCo's arrays in place through the team's index maps, so no (N, ...) temporaries are made per
step.

It serves the standard components (:class:`~mjquad.physics.aero.GroundEffect`,
:class:`~mjquad.physics.aero.BodyDrag`, :class:`~mjquad.physics.aero.RotorInertia`,
:class:`~mjquad.physics.aero.RotorAero`, each on or off, the last with any of its terms);
:func:`plan` returns None for any other component, and the task then runs the reference path.
Compiled with ``cache=True``: the first run on a machine pays the compile (measured in
``benchmarks/bench_loop.py``), later processes load it from numba's cache.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from mjquad.physics import bem
from mjquad.physics.aero import AeroComponent, BodyDrag, GroundEffect, RotorAero, RotorInertia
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
        bem_terms: Rotor-aerodynamics terms on, (4,) bool: thrust, torque, hub force, rolling
            moment (all False without :class:`~mjquad.physics.aero.RotorAero`).
        blade: (R [m], theta0 [rad], theta_tw [rad], Cd / a, 2 rho A [kg/m], w per RPM
            [rad/s], floor of the Newton derivative's root, lowest speed with rotor
            aerodynamics [RPM], largest advance ratio), (9,).
        bem_iterations: Newton steps of the inflow.
        rotor_pos_B, rotor_axis_B: Hub positions (4, 3) m and rotor axes (4, 3), body frame.
        spin: Rotor spins, (4,).
        needs_wind: The body drag or the rotor aerodynamics read the wind.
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
    bem_terms: np.ndarray
    blade: np.ndarray
    bem_iterations: int
    rotor_pos_B: np.ndarray
    rotor_axis_B: np.ndarray
    spin: np.ndarray
    needs_wind: bool

    def args(self) -> tuple:
        """The constants in :func:`substep`'s argument order (after ``wind_W``)."""
        return (self.poly, self.thrust_max_n, self.drag_ratio_m, self.force_dir_B,
                self.ground_k, self.ground_z_min_m, self.drag_coef, self.axis_spin,
                self.inv_tau, self.alpha, self.bem_terms, self.blade, self.bem_iterations,
                self.rotor_pos_B, self.rotor_axis_B, self.spin)


def plan(params: VehicleParams, aero: tuple[AeroComponent, ...], force_dir_B: np.ndarray,
         linear: bool, physics_timestep_s: float) -> SubstepPlan | None:
    """The kernel's constants, or None if a component is not one the kernel implements."""
    known = {GroundEffect: [], BodyDrag: [], RotorInertia: [], RotorAero: []}
    for comp in aero:
        if type(comp) not in known:
            return None
        known[type(comp)].append(comp)
    if any(len(v) > 1 for v in known.values()):
        return None
    ge, drag, inertia, rotor = (v[0] if v else None for v in known.values())
    if rotor is not None and ge is not None and aero.index(rotor) < aero.index(ge):
        return None  # the kernel multiplies the thrust factors in the order ground, inflow
    terms = (np.zeros(4, dtype=bool) if rotor is None else np.array(
        [rotor.scales_thrust, rotor.scales_torque, rotor.hub_force, rotor.rolling_moment]))
    b = rotor.blade if rotor is not None else None
    blade = np.zeros(9) if b is None else np.array([
        b.radius_m, b.pitch_rad, b.twist_rad, b.drag_per_lift_slope,
        2.0 * b.air_density_kgpm3 * b.disc_area_m2, bem.RPM_TO_RADPS, bem.TINY,
        bem.MIN_SPEED_RPM, bem.MAX_ADVANCE_RATIO])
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
        bem_terms=terms,
        blade=blade,
        bem_iterations=bem.INFLOW_ITERATIONS,
        rotor_pos_B=np.ascontiguousarray(params.rotor_pos_B, dtype=float),
        rotor_axis_B=np.ascontiguousarray(params.rotor_axis_B, dtype=float),
        spin=np.asarray(params.spin, dtype=float),
        needs_wind=drag is not None or rotor is not None,
    )


#: Relative Newton step at which one rotor's inflow has converged: ``bem.CONVERGED`` (the
#: numpy reference stops when all rotors have, so both agree to rounding). A literal, as
#: numba's cache keys on this file only; a test checks they are equal.
CONVERGED = 1e-14


@numba.njit(cache=True, nogil=True, fastmath=False)
def inflow_one(nu, m, lam0, G, g0, iterations, tiny):
    """:func:`mjquad.physics.bem.solve_inflow` for one rotor, step for step."""
    slope = lam0 * 0.25 / g0
    hi = 4.0 * G / lam0
    if hi <= nu:
        return nu
    lo = 0.0 if (nu < 0.0 and -nu * m - G / g0 <= 0.0) else nu
    x = 1.0 if (lo <= 1.0 and 1.0 <= hi) else 0.5 * (lo + hi)
    for _ in range(iterations):
        s = np.sqrt(m * m + x * x)
        F = (x - nu) * s - (G - lam0 * x * 0.25) / g0
        if F < 0.0:
            lo = x
        else:
            hi = x
        dF = s + (x - nu) * x / max(s, tiny) + slope
        xn = x - F / dF if dF > 0.0 else lo - 1.0
        if xn >= lo and xn <= hi:
            if abs(xn - x) <= CONVERGED * max(1.0, abs(x)):
                return xn  # converged: the further steps of bem move x by rounding only
            x = xn
        else:
            x = 0.5 * (lo + hi)
    return x


@numba.njit(cache=True, nogil=True, fastmath=False)
def blade_shape(mu, pitch, twist):
    mu2 = mu * mu
    return (1.0 / 6.0 + mu2 * 0.25) * pitch - (1.0 + mu2) * twist * 0.125


@numba.njit(cache=True, nogil=True, fastmath=False)
def rotor_loads_one(t0, w_rpm, v_hub, axis, spin, blade, iterations, out):
    """:func:`mjquad.physics.bem.rotor_loads` for one rotor turning at ``w_rpm`` >=
    ``blade[7]`` with static thrust ``t0``, hub velocity ``v_hub`` (3,) and axis ``axis``
    (3,): writes (T / T0, Q / Q0, H_B (3), Rm_B (3)) into ``out`` (8,)."""
    radius, pitch, twist, cda, two_rho_a = blade[0], blade[1], blade[2], blade[3], blade[4]
    wr = w_rpm * blade[5] * radius
    ax, ay, az = axis[0], axis[1], axis[2]
    v_ax = v_hub[0] * ax + v_hub[1] * ay + v_hub[2] * az
    px = v_hub[0] - v_ax * ax
    py = v_hub[1] - v_ax * ay
    pz = v_hub[2] - v_ax * az
    speed_ip = np.sqrt(px * px + py * py + pz * pz)
    v_h = np.sqrt(t0 / two_rho_a)
    lam0 = v_h / wr
    mu_free = speed_ip / wr
    cap = blade[8] / max(mu_free, blade[6]) if mu_free > blade[8] else 1.0
    mu = mu_free * cap
    G0 = blade_shape(0.0, pitch, twist)
    g0 = G0 - lam0 * 0.25
    G = blade_shape(mu, pitch, twist)
    x = inflow_one(v_ax / v_h, mu / lam0, lam0, G, g0, iterations, blade[6])
    lam = lam0 * x
    out[0] = max((G - lam0 * x * 0.25) / g0, 0.0)
    cda8 = cda * 0.125
    out[1] = max(((1.0 + mu * mu) * cda8 + lam * (G0 - lam * 0.25))
                 / (cda8 + lam0 * (G0 - lam0 * 0.25)), 0.0)
    per = t0 / g0 / wr * cap
    h = -(per * 0.25 * (cda + lam * (pitch - 0.5 * twist)))
    r = -(spin * per * radius * (G0 - lam * 0.125))
    out[2], out[3], out[4] = h * px, h * py, h * pz
    out[5], out[6], out[7] = r * px, r * py, r * pz


@numba.njit(cache=True, nogil=True, fastmath=False)
def substep(xmat, qvel, site_xpos, ctrl, xfrc, body_ids, qvel_idx, site_ids, thrust_ids,
            drag_ids, speed, cmd, wind_W, poly, thrust_max, drag_ratio, force_dir_B, ground_k,
            ground_z_min, drag_coef, axis_spin, inv_tau, alpha, bem_terms, blade,
            bem_iterations, rotor_pos_B, rotor_axis_B, spin, thrust_out, drag_out):
    """One physics step's rotor forces for N drones, then the motor lag; returns the number
    of rotor thrusts clipped to ``thrust_max``.

    Args:
        xmat, qvel, site_xpos, ctrl, xfrc: MuJoCo's ``data`` arrays (written in place: ctrl
            and xfrc_applied).
        body_ids (N,), qvel_idx (N, 6), site_ids (N, 4), thrust_ids (N, 4), drag_ids (N, 4):
            The team's index maps.
        speed (N, 4), cmd (N, 4): Rotor speeds and held commands, RPM; ``speed`` advances.
        wind_W (N, 3): Wind velocity at each drone, m/s.
        poly ... spin: :class:`SubstepPlan`'s fields (:meth:`SubstepPlan.args`).
        thrust_out (N, 4): Receives the thrusts applied, N.
        drag_out (N, 3): Receives the body drag force, body frame, N.
    """
    n = speed.shape[0]
    c0, c1, c2, c3 = poly[0], poly[1], poly[2], poly[3]
    bem_on = bem_terms[0] or bem_terms[1] or bem_terms[2] or bem_terms[3]
    clipped = 0
    R = np.empty((3, 3))
    F = np.empty(3)
    tau = np.empty(3)
    h = np.empty(3)
    v_B = np.empty(3)
    v_hub = np.empty(3)
    loads = np.empty(8)
    for i in range(n):
        b = body_ids[i]
        for r in range(3):
            for c in range(3):
                R[r, c] = xmat[b, 3 * r + c]
        F[:] = 0.0
        tau[:] = 0.0
        h[:] = 0.0
        # Air-relative velocity in body axes: v_B = R^T (v - wind).
        for j in range(3):
            acc = 0.0
            for r in range(3):
                acc += (qvel[qvel_idx[i, r]] - wind_W[i, r]) * R[r, j]
            v_B[j] = acc
        wx, wy, wz = qvel[qvel_idx[i, 3]], qvel[qvel_idx[i, 4]], qvel[qvel_idx[i, 5]]
        for k in range(4):
            w = speed[i, k]
            if c0 == 0.0 and c1 == 0.0:
                t0 = w * w * (c3 * w + c2)
            else:
                t0 = ((c3 * w + c2) * w + c1) * w + c0
            scale = 1.0
            if ground_k > 0.0:
                z = site_xpos[site_ids[i, k], 2]
                if z < ground_z_min:
                    z = ground_z_min
                scale = 1.0 / (1.0 - ground_k / (z * z))
            q = drag_ratio * t0
            if bem_on and w >= blade[7]:
                rx, ry, rz = rotor_pos_B[k, 0], rotor_pos_B[k, 1], rotor_pos_B[k, 2]
                v_hub[0] = v_B[0] + (wy * rz - wz * ry)
                v_hub[1] = v_B[1] + (wz * rx - wx * rz)
                v_hub[2] = v_B[2] + (wx * ry - wy * rx)
                rotor_loads_one(t0, w, v_hub, rotor_axis_B[k], spin[k], blade, bem_iterations,
                             loads)
                if bem_terms[0]:
                    scale *= loads[0]
                if bem_terms[1]:
                    q *= loads[1]
                if bem_terms[2]:  # hub force at the hub: F += H, tau += r x H
                    hx, hy, hz = loads[2], loads[3], loads[4]
                    F[0] += hx
                    F[1] += hy
                    F[2] += hz
                    tau[0] += ry * hz - rz * hy
                    tau[1] += rz * hx - rx * hz
                    tau[2] += rx * hy - ry * hx
                if bem_terms[3]:
                    for j in range(3):
                        tau[j] += loads[5 + j]
            t = t0 * scale
            if t > thrust_max:
                t = thrust_max
                clipped += 1
            thrust_out[i, k] = t
            ctrl[thrust_ids[i, k]] = t
            ctrl[drag_ids[i, k]] = q
            rate = (cmd[i, k] - w) * inv_tau
            for j in range(3):
                F[j] += t * force_dir_B[k, j]
                h[j] += w * axis_spin[k, j]
                tau[j] -= rate * axis_spin[k, j]
        # Body drag on the air-relative velocity, in body axes.
        for j in range(3):
            d = -drag_coef[j] * v_B[j] * abs(v_B[j])
            drag_out[i, j] = d
            F[j] += d
        # Gyroscopic torque: tau -= w_B x h.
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


@numba.njit(cache=True, nogil=True, fastmath=False)
def body_to_world(xmat, body_ids, f_B, out):
    """``out[i] = R_WB f_B[i]`` with R_WB body ``body_ids[i]``'s rotation in MuJoCo's ``xmat``
    (nbody, 9), for (N, 3) vectors (the reference: ``einsum("nij,nj->ni", R, f_B)``, equal to
    rounding: the sums here run in index order)."""
    for i in range(f_B.shape[0]):
        b = body_ids[i]
        for r in range(3):
            out[i, r] = (xmat[b, 3 * r] * f_B[i, 0] + xmat[b, 3 * r + 1] * f_B[i, 1]
                         + xmat[b, 3 * r + 2] * f_B[i, 2])


@numba.njit(cache=True, nogil=True, fastmath=False)
def all_finite(a, b):
    """Whether every element of the 1-D arrays ``a`` and ``b`` is finite (``qpos``, ``qvel``)."""
    for x in a:
        if not np.isfinite(x):
            return False
    for x in b:  # noqa: SIM110  (explicit loops compile to a tight scan; no generators)
        if not np.isfinite(x):
            return False
    return True


@numba.njit(cache=True, nogil=True, fastmath=False)
def only_resting(geom1, geom2, geom_drone, active, floor_id):
    """Whether every contact (geoms ``geom1[k]``, ``geom2[k]``) is one the end-of-step check
    lets pass: a drone whose motors are off on the floor, a drone's geoms with each other, or
    no drone at all (``geom_drone`` maps a geom to its drone, -1 for none)."""
    for k in range(geom1.shape[0]):
        d1, d2 = geom_drone[geom1[k]], geom_drone[geom2[k]]
        if d1 >= 0 and d2 >= 0:
            if d1 != d2:
                return False
        elif d1 >= 0 or d2 >= 0:
            drone, other = (d1, geom2[k]) if d1 >= 0 else (d2, geom1[k])
            if other != floor_id or active[drone]:
                return False
    return True


_WARM = False  # warm_up() has run in this process


def warm_up() -> float:
    """Compiles the kernels, or loads them from numba's cache, with one-drone calls on dummy
    arrays; returns the seconds it took (0 when already loaded in this process). The builder
    calls it, so that the stepping loop never pays the compile."""
    global _WARM
    if _WARM:
        return 0.0
    import time

    t0 = time.perf_counter()
    z = np.zeros
    body_to_world(z((2, 9)), np.ones(1, np.int64), z((1, 3)), z((1, 3)))
    all_finite(z(7), z(6))
    pairs = z((2, 2), np.int32)  # MuJoCo's contact fields: strided int32 views (one row: C)
    for rows in (pairs[:, 0], pairs[:1, 0]):
        only_resting(rows, rows, z(1, np.int64), z(1, bool), 0)
    still = z((1, 3))
    moving = z((1, 3))
    moving.flags.writeable = False  # wind fields hand out read-only arrays
    for wind in (still, moving):
        substep(z((1, 9)), z(6), z((4, 3)), z(8), z((1, 6)), z(1, np.int64),
                np.arange(6, dtype=np.int64)[None], np.arange(4, dtype=np.int64)[None],
                np.arange(4, dtype=np.int64)[None], np.arange(4, 8, dtype=np.int64)[None],
                z((1, 4)), z((1, 4)), wind, z(4), 1.0, 0.0, z((4, 3)), 0.0, 0.0, z(3),
                z((4, 3)), 1.0, 1.0, z(4, dtype=bool), z(9), 1, z((4, 3)), z((4, 3)), z(4),
                z((1, 4)), z((1, 3)))
    _WARM = True
    return time.perf_counter() - t0
