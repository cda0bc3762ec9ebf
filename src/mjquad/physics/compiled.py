"""Compiled (numba) building blocks of the per-control-step path: numpy's summation orders,
the Z-Y-X Euler angles and rates of the sensors, and the mixer with its inverse thrust map.

The numpy code (:mod:`mjquad.physics.rotations`, :class:`mjquad.physics.mixer.Mixer`) stays the
reference implementation; these kernels give the *same bits* on this build, so switching
between the paths leaves every golden metric unchanged (a golden run moves when U is
perturbed by one ulp: 1e-9 is below the chaos of a 110 s formation flight). Two things make
that possible:

* **Summation order.** numpy's small products do not all sum left to right: ``a @ B.T`` with
  two or more rows goes to OpenBLAS's dgemm (a fused multiply-add chain, :func:`dot4_fma`), a
  single row and a matrix-vector product with two or more rows to numpy's own pairwise dot
  (:func:`dot4_pair`), a one-row matrix-vector product to ddot (an FMA chain), and
  ``einsum("ni,ni->n")`` of three terms adds the first and last first. The helpers below
  reproduce each; ``tests/test_control_kernel.py`` checks them against numpy for many team
  sizes.
* **Transcendentals.** numpy's ``arcsin``, ``arctan2`` and ``tan`` run Intel's SVML on
  AVX-512 machines, which differs from the C library numba calls in the last bit for ~5 % of
  arguments (``sin``, ``cos`` and ``sqrt`` agree). So the kernels stop where one of those is
  needed, numpy evaluates it on the whole team's (N,) array in one ufunc call, and the next
  kernel carries on: a few calls per step instead of dozens.

Every kernel has an explicit signature with ``'A'``-layout (any strides) arrays, inputs
read-only: :func:`warm_up` compiles them, or loads them from numba's cache, at construction
and then disables compilation, so the stepping loop can never compile (an argument of an
unexpected dtype raises TypeError; the callers then convert and retry).
"""

from __future__ import annotations

import time

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

#: numba options of every kernel: cached, GIL-free, IEEE arithmetic (no fastmath).
JIT_OPTIONS = dict(cache=True, nogil=True, fastmath=False)
F8 = types.float64
I8 = types.int64
R1 = types.Array(F8, 1, "A", readonly=True)
R2 = types.Array(F8, 2, "A", readonly=True)
W1 = types.Array(F8, 1, "A")
W2 = types.Array(F8, 2, "A")
B1 = types.Array(types.boolean, 1, "A", readonly=True)

#: Every dispatcher :func:`warm_up` compiles, with its signature (filled by :func:`kernel`).
KERNELS: list[tuple[numba.core.registry.CPUDispatcher, tuple]] = []


def kernel(*sig):
    """Decorator: a cached, GIL-free numba function compiled for ``sig`` by :func:`warm_up`."""
    def wrap(fn):
        d = numba.njit(**JIT_OPTIONS)(fn)
        KERNELS.append((d, sig))
        return d
    return wrap


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c with one rounding (LLVM's llvm.fma.f64: the FMA instruction)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@numba.njit(**JIT_OPTIONS)
def dot4_fma(a0, a1, a2, a3, b0, b1, b2, b3):
    """sum a_k b_k as OpenBLAS's dgemm/ddot kernels sum it: an FMA chain."""
    return fma(a3, b3, fma(a2, b2, fma(a1, b1, a0 * b0)))


@numba.njit(**JIT_OPTIONS)
def dot4_pair(a0, a1, a2, a3, b0, b1, b2, b3):
    """sum a_k b_k as numpy's own dot loop sums it: (p0 + p2) + (p1 + p3)."""
    return (a0 * b0 + a2 * b2) + (a1 * b1 + a3 * b3)


@numba.njit(**JIT_OPTIONS)
def norm3_sq(f0, f1, f2):
    """``np.einsum("ni,ni->n", f, f)`` of one row: (f0^2 + f2^2) + f1^2."""
    return (f0 * f0 + f2 * f2) + f1 * f1


@numba.njit(**JIT_OPTIONS)
def wrap_angle(a):
    """:func:`mjquad.control.base.wrap_angle` of one angle, [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@numba.njit(**JIT_OPTIONS)
def clip(x, lo, hi):
    """``np.clip(x, lo, hi)`` of one value (min(max(x, lo), hi))."""
    if x < lo:
        x = lo
    if x > hi:
        x = hi
    return x


# ---------------------------------------------------------------------------------- sensors

@kernel(R2, W2)
def euler_args(q_WB, args):
    """Arguments of :func:`mjquad.physics.rotations.euler_zyx`'s inverse functions: rows of
    ``args`` (5, N) = numerators of roll and yaw, their denominators, clipped sin(pitch)."""
    for i in range(q_WB.shape[0]):
        w, x, y, z = q_WB[i, 0], q_WB[i, 1], q_WB[i, 2], q_WB[i, 3]
        args[0, i] = 2 * (w * x + y * z)
        args[1, i] = 2 * (w * z + x * y)
        args[2, i] = 1 - 2 * (x * x + y * y)
        args[3, i] = 1 - 2 * (y * y + z * z)
        args[4, i] = clip(2 * (w * y - z * x), -1.0, 1.0)


@kernel(R2, R1, R2, W2, W2)
def euler_out(ang, tan_theta, w_B, rpy, rates):
    """Roll, pitch, yaw (N, 3) from ``ang`` (3, N: roll, yaw, pitch) and
    :func:`mjquad.physics.rotations.euler_rates` from tan(pitch) (N,) and w_B (N, 3)."""
    for i in range(w_B.shape[0]):
        phi, theta = ang[0, i], ang[2, i]
        rpy[i, 0], rpy[i, 1], rpy[i, 2] = phi, theta, ang[1, i]
        p, q, r = w_B[i, 0], w_B[i, 1], w_B[i, 2]
        sphi, cphi = np.sin(phi), np.cos(phi)
        ctheta = np.cos(theta)
        if ctheta < 1e-6:
            ctheta = 1e-6
        a = q * sphi + r * cphi
        rates[i, 0] = p + a * tan_theta[i]
        rates[i, 1] = q * cphi - r * sphi
        rates[i, 2] = a / ctheta


def euler_zyx_and_rates(q_WB: np.ndarray, w_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``euler_zyx(q_WB)`` and ``euler_rates(rpy, w_B)`` bit for bit, in five calls.

    Args:
        q_WB: (N, 4) unit quaternions (w, x, y, z).
        w_B: (N, 3) body rates, rad/s.

    Returns:
        (rpy (N, 3) rad, Euler angle rates (N, 3) rad/s), new arrays.
    """
    n = q_WB.shape[0]
    args = np.empty((5, n))
    ang = np.empty((3, n))
    rpy, rates = np.empty((n, 3)), np.empty((n, 3))
    try:
        euler_args(q_WB, args)
    except TypeError:  # not float64: convert once
        q_WB, w_B = np.asarray(q_WB, float), np.asarray(w_B, float)
        euler_args(q_WB, args)
    np.arctan2(args[:2], args[2:4], out=ang[:2])
    np.arcsin(args[4], out=ang[2])
    tan_theta = np.tan(ang[2])
    try:
        euler_out(ang, tan_theta, w_B, rpy, rates)
    except TypeError:
        euler_out(ang, tan_theta, np.asarray(w_B, float), rpy, rates)
    return rpy, rates


# ------------------------------------------------------------------------------------ rotors

@kernel(R2, F8, F8, W2)
def clip_commands(cmd, lo, hi, out):
    """:meth:`mjquad.physics.rotor.RotorBank.command` for the team: ``out = np.clip(cmd, lo,
    hi)`` (NaN stays NaN); returns how many commands the clip moved by more than 1e-9."""
    moved = 0
    for i in range(cmd.shape[0]):
        for r in range(cmd.shape[1]):
            x = cmd[i, r]
            c = clip(x, lo, hi)
            if abs(c - x) > 1e-9:
                moved += 1
            out[i, r] = c
    return moved


# ------------------------------------------------------------------------------------ mixer

@numba.njit(**JIT_OPTIONS)
def _interp(x, xp, fp):
    """``np.interp(x, xp, fp)`` of one value (xp increasing), the same arithmetic."""
    last = xp.shape[0] - 1
    if x != x:
        return x
    if x < xp[0]:
        return fp[0]
    if x >= xp[last]:
        return fp[last]
    j = np.searchsorted(xp, x, side="right") - 1
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (x - xp[j]) + fp[j]


@numba.njit(**JIT_OPTIONS)
def _scale_k(b, d, t_min, t_max):
    """:meth:`Mixer._scale` of one drone: largest k in [0, 1], b + k d within the limits."""
    k = np.inf
    for r in range(4):
        if abs(d[r]) > 1e-12:
            room = t_max - b[r] if d[r] > 0 else t_min - b[r]
            kr = room / d[r]
        else:
            kr = 1.0
        if kr < k:
            k = kr
    return clip(k, 0.0, 1.0)


@kernel(R2, B1, types.boolean, R2, F8, F8, R1, R1, R1, F8, W2, W1)
def mix(u, active, use_active, inverse, t_min, t_max, c, s_grid, w_grid, w_max, rpm, counts):
    """:meth:`mjquad.physics.mixer.Mixer.speeds_from_u` for the team, step for step.

    Args:
        u: (N, 4) U1 [N], U2..U4 [N m].
        active: (N,) drones whose saturations count (read when ``use_active``).
        inverse: (4, 4) inverse mixer matrix.
        t_min, t_max: Thrust range of a rotor, N.
        c: Thrust polynomial (c0..c3); s_grid, w_grid, w_max: its inverse's table.
        rpm: (N, 4) receives the speed commands, RPM.
        counts: (2,) receives (drone-steps saturated, rotor commands out of range).
    """
    n = u.shape[0]
    exact = np.empty((n, 4))
    T = np.empty(4)
    base = np.empty(4)
    rp = np.empty(4)
    yaw = np.empty(4)
    pair = n == 1  # one row: numpy's own dot; more: dgemm
    sat = 0
    rotor_sat = 0
    for i in range(n):
        u0, u1, u2, u3 = u[i, 0], u[i, 1], u[i, 2], u[i, 3]
        for r in range(4):
            m0, m1, m2, m3 = inverse[r, 0], inverse[r, 1], inverse[r, 2], inverse[r, 3]
            exact[i, r] = (dot4_pair(u0, u1, u2, u3, m0, m1, m2, m3) if pair
                           else dot4_fma(u0, u1, u2, u3, m0, m1, m2, m3))
    for i in range(n):
        outside = 0
        for r in range(4):
            e = exact[i, r]
            if not (e >= t_min and e <= t_max):
                outside += 1
        if outside == 0:
            for r in range(4):
                T[r] = exact[i, r]
        else:
            if not use_active or active[i]:
                sat += 1
                rotor_sat += outside
            u0, u1, u2, u3 = u[i, 0], u[i, 1], u[i, 2], u[i, 3]
            for r in range(4):
                base[r] = clip(u0 * inverse[r, 0], t_min, t_max)
                rp[r] = (u1 * inverse[r, 1] + u2 * inverse[r, 2] if pair
                         else fma(u2, inverse[r, 2], u1 * inverse[r, 1]))
                yaw[r] = u3 * inverse[r, 3]
            k = _scale_k(base, rp, t_min, t_max)
            for r in range(4):
                base[r] = base[r] + k * rp[r]
            k = _scale_k(base, yaw, t_min, t_max)
            for r in range(4):
                T[r] = clip(base[r] + k * yaw[r], t_min, t_max)
        for r in range(4):  # thrust_poly.Inverse: table, then one Newton step
            t = max(T[r], 0.0)
            w = _interp(np.sqrt(t), s_grid, w_grid)
            d = (3.0 * c[3] * w + 2.0 * c[2]) * w + c[1]
            if c[0] == 0.0 and c[1] == 0.0:
                ev = w * w * (c[3] * w + c[2])
            else:
                ev = ((c[3] * w + c[2]) * w + c[1]) * w + c[0]
            w -= (ev - t) / d if d > 0 else 0.0
            rpm[i, r] = min(w, w_max)
    counts[0] = sat
    counts[1] = rotor_sat


_ready: set[int] = set()


def warm_up() -> float:
    """Compiles every registered kernel (this module's, and :mod:`mjquad.control.kernel`'s
    once imported) for its signature, or loads it from numba's cache, then disables further
    compilation; returns the seconds it took (0 when all were ready in this process)."""
    if len(_ready) == len(KERNELS):
        return 0.0
    t0 = time.perf_counter()
    for d, sig in KERNELS:
        if id(d) not in _ready:
            d.compile(sig)
            d.disable_compile()
            _ready.add(id(d))
    return time.perf_counter() - t0
