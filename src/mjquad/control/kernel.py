"""Compiled (numba) control laws of the whole team: PID and backstepping, command filter included.

Each law runs in three kernels over ``(N, ...)`` arrays, split where numpy's ``arcsin`` must
be evaluated (its SVML result differs from the C library's in the last bit; see
:mod:`mjquad.physics.compiled`): :func:`pid_position` / :func:`backstepping_position` (position
loop up to the roll reference's sine, U1, the rate and coupling terms; every input array passes
through this first call, so a dtype the signature refuses raises before any state moves),
:func:`tilt_theta_arg` (the pitch reference's sine) and :func:`pid_attitude` /
:func:`backstepping_attitude` (command filter, attitude law). The numpy code in
:mod:`mjquad.control.pid`, :mod:`mjquad.control.backstepping` and
:mod:`mjquad.control.command_filter` is the reference: the kernels repeat its arithmetic
operation for operation, and ``tests/test_control_kernel.py`` requires the same U, integrals
and filter states.

Gains come packed in one ``(rows, k)`` array per law, rows = 1 (one gain set for the team) or
N (one per drone); the column layouts are :data:`PID_COLUMNS` and :data:`BS_COLUMNS`.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types

from mjquad.physics.compiled import (
    F8,
    JIT_OPTIONS,
    R1,
    R2,
    W1,
    W2,
    clip,
    dot4_fma,
    dot4_pair,
    kernel,
    norm3_sq,
    wrap_angle,
)

#: Columns of the PID gain array: kp, kd, ki, integral limit (x, y, z each), integral band,
#: tilt limit, c_rate, c_coupling, c_angle (roll, pitch, yaw each).
PID_COLUMNS = 23
#: The tilt limit's column in the PID gain array.
PID_TILT_COLUMN = 13
#: Columns of the backstepping gain array: pos_a, pos_b (x, y, z), tilt limit, att_a, att_b,
#: kp_int, ki_int, kd_int (roll, pitch, yaw), integral limit, then the command filter's wn,
#: safe wn (1 where off), off (1.0 for an axis without a filter) and its transition Phi over
#: one control period, p00, p01, p10, p11 (roll, pitch, yaw each).
BS_COLUMNS = 44
#: The tilt limit's column in the backstepping gain array.
BS_TILT_COLUMN = 6


@numba.njit(**JIT_OPTIONS)
def _thrust_direction(i, f0, f1, f2, yaw, mg, mg_min, scratch, sin_phi):
    """:func:`mjquad.control.base.desired_attitude` of drone i from the force m a, up to the
    arcsin of the roll reference."""
    fz = f2 + mg
    if fz < mg_min:  # never ask for downward thrust
        fz = mg_min
    u1 = np.sqrt(norm3_sq(f0, f1, fz))
    ux, uy = f0 / u1, f1 / u1
    s, c = np.sin(yaw), np.cos(yaw)
    sin_phi[i] = clip(ux * s - uy * c, -1.0, 1.0)
    scratch[i, 0], scratch[i, 1], scratch[i, 2], scratch[i, 3], scratch[i, 4] = ux, uy, s, c, fz


@numba.njit(**JIT_OPTIONS)
def _collective(f_z, roll, pitch):
    """:func:`mjquad.control.base.collective_thrust` of one drone, N."""
    c = np.cos(roll) * np.cos(pitch)
    if c < 0.5:
        c = 0.5
    return f_z / c


@kernel(R2, R2, R2, R2, R2, R2, R2, R1, F8, F8, F8, F8, R2, W2, W2, W1, W2)
def pid_position(p_W, v_W, rpy, rate, ref_p, ref_v, ref_a, yaw, dt, m, mg, mg_min, G,
                 integral, scratch, sin_phi, u):
    """PID position loop, the thrust direction up to arcsin(phi), U1 and the rate terms.

    Advances ``integral`` (N, 3); writes ``scratch`` (N, 5) = (ux, uy, sin yaw, cos yaw, f_z),
    ``sin_phi`` (N,), the clipped sine of the roll reference, U1 into ``u[:, 0]`` and the
    rate and coupling terms of U2..U4 into ``u[:, 1:]`` (:func:`pid_attitude` adds the rest).
    """
    for i in range(p_W.shape[0]):
        g = i if G.shape[0] > 1 else 0
        f0 = f1 = f2 = 0.0
        for j in range(3):
            e_p = ref_p[i, j] - p_W[i, j]
            e_v = ref_v[i, j] - v_W[i, j]
            lim = G[g, 9 + j]
            x = integral[i, j] + (e_p if abs(e_p) < G[g, 12] else 0.0) * dt
            x = clip(x, -lim, lim)
            integral[i, j] = x
            a = ref_a[i, j] + G[g, j] * e_p + G[g, 3 + j] * e_v + G[g, 6 + j] * x
            if j == 0:
                f0 = m * a
            elif j == 1:
                f1 = m * a
            else:
                f2 = m * a
        _thrust_direction(i, f0, f1, f2, yaw[i], mg, mg_min, scratch, sin_phi)
        u[i, 0] = _collective(scratch[i, 4], rpy[i, 0], rpy[i, 1])
        x0, x1, x2 = rate[i, 0], rate[i, 1], rate[i, 2]
        # Coupling products x4 x6, x2 x6, x2 x4 (pitch*yaw, roll*yaw, roll*pitch rates).
        u[i, 1] = G[g, 14] * x0 + G[g, 17] * (x1 * x2)
        u[i, 2] = G[g, 15] * x1 + G[g, 18] * (x0 * x2)
        u[i, 3] = G[g, 16] * x2 + G[g, 19] * (x0 * x1)


@kernel(R1, R2, W1)
def tilt_theta_arg(phi, scratch, sin_theta):
    """The clipped sine of the pitch reference, (ux c + uy s) / cos(phi), (N,)."""
    for i in range(phi.shape[0]):
        ux, uy, s, c = scratch[i, 0], scratch[i, 1], scratch[i, 2], scratch[i, 3]
        sin_theta[i] = clip((ux * c + uy * s) / np.cos(phi[i]), -1.0, 1.0)


@kernel(R2, R1, R1, R1, R2, W2)
def pid_attitude(rpy, yaw, phi, theta, G, u):
    """Adds the FL-PD angle terms c_angle wrap(rpy_d - rpy) to ``u[:, 1:]``."""
    for i in range(rpy.shape[0]):
        g = i if G.shape[0] > 1 else 0
        lim = G[g, 13]
        u[i, 1] += G[g, 20] * wrap_angle(clip(phi[i], -lim, lim) - rpy[i, 0])
        u[i, 2] += G[g, 21] * wrap_angle(clip(theta[i], -lim, lim) - rpy[i, 1])
        u[i, 3] += G[g, 22] * wrap_angle(yaw[i] - rpy[i, 2])


@kernel(R2, R2, R2, R2, R2, R2, R2, R2, R1, F8, F8, F8, R2, R1, R1, R1, W2, W1, W2)
def backstepping_position(p_W, v_W, rpy, rate, rpm, ref_p, ref_v, ref_a, yaw, m, mg, mg_min,
                          G, inertia, a, h_per_rpm, scratch, sin_phi, u):
    """Backstepping position loop (model.md 4.2), the thrust direction up to arcsin(phi), U1
    and the attitude coupling f(x) (body gyro and rotor gyroscopic terms).

    Writes ``scratch`` (N, 8) = (ux, uy, sin yaw, cos yaw, f_z, f roll, f pitch, f yaw),
    ``sin_phi`` (N,) and U1 into ``u[:, 0]``.
    """
    n = p_W.shape[0]
    for i in range(n):
        g = i if G.shape[0] > 1 else 0
        f0 = f1 = f2 = 0.0
        for j in range(3):
            pa, pb = G[g, j], G[g, 3 + j]
            za = ref_p[i, j] - p_W[i, j]
            zb = v_W[i, j] - ref_v[i, j] - pa * za
            acc = ref_a[i, j] + za - pa * (zb + pa * za) - pb * zb
            if j == 0:
                f0 = m * acc
            elif j == 1:
                f1 = m * acc
            else:
                f2 = m * acc
        _thrust_direction(i, f0, f1, f2, yaw[i], mg, mg_min, scratch, sin_phi)
        u[i, 0] = _collective(scratch[i, 4], rpy[i, 0], rpy[i, 1])
        x0, x1, x2 = rate[i, 0], rate[i, 1], rate[i, 2]
        w0, w1, w2, w3 = rpm[i, 0], rpm[i, 1], rpm[i, 2], rpm[i, 3]
        h0, h1, h2, h3 = h_per_rpm[0], h_per_rpm[1], h_per_rpm[2], h_per_rpm[3]
        # Jr sum s_i Omega_i in numpy's matrix-vector order (ddot for one row, else pairwise).
        H = (dot4_fma(w0, w1, w2, w3, h0, h1, h2, h3) if n == 1
             else dot4_pair(w0, w1, w2, w3, h0, h1, h2, h3))
        f = a[0] * x1 * x2
        f -= H * x1 / inertia[0]
        scratch[i, 5] = f
        f = a[1] * x0 * x2
        f += H * x0 / inertia[1]
        scratch[i, 6] = f
        scratch[i, 7] = a[2] * x0 * x1


@kernel(R2, R2, R1, R1, R1, R2, F8, R2, R1, types.boolean, types.boolean, W2, W2, W2, W2, W2,
        W2)
def backstepping_attitude(rpy, rate, yaw, phi, theta, scratch, dt, G, inertia, started,
                          integral_variant, c_prev, r, r_d, r_dd, integral, u):
    """The command filter and the backstepping attitude law: U2..U4 into ``u[:, 1:]``.

    Args:
        started: The filter has a previous command (else it starts at rest on this one).
        integral_variant: The seed's integral law (else Bouabdallah's).
        c_prev, r, r_d, r_dd: The command filter's state (N, 3), advanced in place.
        integral: (N, 3) attitude error integrals of the integral variant, advanced in place.
    """
    for i in range(rpy.shape[0]):
        g = i if G.shape[0] > 1 else 0
        lim = G[g, 6]
        for j in range(3):
            if j == 0:
                cmd = clip(phi[i], -lim, lim)
            elif j == 1:
                cmd = clip(theta[i], -lim, lim)
            else:
                cmd = yaw[i]
            if not started or G[g, 29 + j] != 0.0:  # at rest on the command / no filter
                r[i, j], r_d[i, j], r_dd[i, j] = cmd, 0.0, 0.0
            else:  # the exact first-order-hold step of command_filter.CommandFilter
                wn = G[g, 23 + j]
                dc = wrap_angle(cmd - c_prev[i, j])
                d = wrap_angle(r[i, j] - c_prev[i, j])
                c_dot = dc / dt
                y1_star = -2.0 * c_dot / G[g, 26 + j]
                y1, y2 = d - y1_star, r_d[i, j] - c_dot
                d_new = y1_star + G[g, 32 + j] * y1 + G[g, 35 + j] * y2
                rd_new = c_dot + G[g, 38 + j] * y1 + G[g, 41 + j] * y2
                r_d[i, j] = rd_new
                r[i, j] = cmd + d_new
                r_dd[i, j] = -(wn * wn) * d_new - 2.0 * wn * rd_new
            c_prev[i, j] = cmd
            e = wrap_angle(r[i, j] - rpy[i, j])
            e_dot = r_d[i, j] - rate[i, j]
            if integral_variant:
                lim_i = G[g, 22]
                x = clip(integral[i, j] + e * dt, -lim_i, lim_i)
                integral[i, j] = x
                v = r_dd[i, j] + G[g, 13 + j] * e + G[g, 16 + j] * x + G[g, 19 + j] * e_dot
            else:
                aa, ab = G[g, 7 + j], G[g, 10 + j]
                z2 = -e_dot - aa * e
                v = r_dd[i, j] + e - aa * (z2 + aa * e) - ab * z2
            u[i, 1 + j] = inertia[j] * (v - scratch[i, 5 + j])
