"""Compiled per-step kernels of the guidance layer (numba, ``cache=True``, ``nogil=True``).

Each kernel does, in one call over the team, what a few dozen small numpy calls did; the numpy
code beside each (``*_reference``) is the reference implementation, and a test requires the
same outputs to 1e-12 on random states. The kernels evaluate every expression in the
reference's order without fast-math (no reassociation, no fused multiply-add), so in practice
they agree to the last bit; the rotation of the slot offsets into the world frame stays a numpy
matrix product (:func:`follower_refs` takes it already rotated).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, fastmath=False)
def separation_sum(n: int, i: np.ndarray, d_vec: np.ndarray, d2: np.ndarray, radius_m: float,
                   gain_per_s: float) -> np.ndarray:
    """:func:`mjquad.team.formation.separation_from_pairs`: the pairs' pushes summed per
    receiver in pair order, horizontal, (n, 3) m/s."""
    v = np.zeros((n, 3))
    for m in range(i.shape[0]):
        d = math.sqrt(d2[m])
        f = gain_per_s * (radius_m - d) / d
        k = i[m]
        v[k, 0] += f * d_vec[m, 0]
        v[k, 1] += f * d_vec[m, 1]
    return v


@numba.njit(cache=True, nogil=True, fastmath=False, inline="always")
def add_push(v: np.ndarray, k: int, own_W: np.ndarray, heard_W: np.ndarray, m: int,
             r2: float, radius_m: float, gain_per_s: float) -> None:
    """Adds to ``v[k]`` the horizontal push of member k (at ``own_W[k]``) away from the
    position ``heard_W[m]``, if strictly inside the reach and not coincident (the one pair
    rule of every separation kernel)."""
    dx = own_W[k, 0] - heard_W[m, 0]
    dy = own_W[k, 1] - heard_W[m, 1]
    dz = own_W[k, 2] - heard_W[m, 2]
    d2 = (dx * dx + dz * dz) + dy * dy
    if d2 < r2 and d2 > 1e-18:
        d = math.sqrt(d2)
        f = gain_per_s * (radius_m - d) / d
        v[k, 0] += f * dx
        v[k, 1] += f * dy


@numba.njit(cache=True, nogil=True, fastmath=False)
def separation_brute(own_W: np.ndarray, heard_W: np.ndarray, receivers: np.ndarray,
                     alive: np.ndarray, radius_m: float, gain_per_s: float) -> np.ndarray:
    """Separation pushes of a small loss-free team by brute force, (N, 3) m/s: receiver i at
    ``own_W[i]`` against every alive sender j != i at ``heard_W[j]`` (what every receiver
    heard); :func:`mjquad.team.formation.separation_push` on the equivalent (N, N) view.

    The squared distance is summed as numpy's einsum does, (x^2 + z^2) + y^2.
    """
    n = own_W.shape[0]
    r2 = radius_m * radius_m
    v = np.zeros((n, 3))
    for i in range(n):
        if not receivers[i]:
            continue
        for j in range(n):
            if j == i or not alive[j]:
                continue
            add_push(v, i, own_W, heard_W, j, r2, radius_m, gain_per_s)
    return v


@numba.njit(cache=True, nogil=True, fastmath=False)
def separation_pairs(n: int, i: np.ndarray, own_W: np.ndarray, heard_W: np.ndarray,
                     radius_m: float, gain_per_s: float) -> np.ndarray:
    """Separation pushes from candidate pairs, (n, 3) m/s: pair m is receiver ``i[m]`` at its
    own position against the neighbour it heard at ``heard_W[m]``; pairs sorted by (receiver,
    sender), those not strictly inside the reach (or coincident) ignored."""
    r2 = radius_m * radius_m
    v = np.zeros((n, 3))
    for m in range(i.shape[0]):
        add_push(v, i[m], own_W, heard_W, m, r2, radius_m, gain_per_s)
    return v


@numba.njit(cache=True, nogil=True, fastmath=False)
def move_carrots(v_ff: np.ndarray, aim: np.ndarray, carrot: np.ndarray, v_sep: np.ndarray,
                 active: np.ndarray, k_pull: float, v_max: float, dt: float) -> np.ndarray:
    """One step of the rate-limited references (see :func:`move_carrots_reference`); moves
    ``carrot`` (N, 3) m in place and returns the references' velocities (N, 3) m/s."""
    n = v_ff.shape[0]
    v_cmd = np.zeros((n, 3))
    for i in range(n):
        carrot[i, 2] = aim[i, 2]
        if not active[i]:
            continue
        x = v_ff[i, 0] + k_pull * (aim[i, 0] - carrot[i, 0]) + v_sep[i, 0]
        y = v_ff[i, 1] + k_pull * (aim[i, 1] - carrot[i, 1]) + v_sep[i, 1]
        speed = math.sqrt(x * x + y * y)
        scale = min(1.0, v_max / max(speed, 1e-12))
        x *= scale
        y *= scale
        v_cmd[i, 0] = x
        v_cmd[i, 1] = y
        carrot[i, 0] += x * dt
        carrot[i, 1] += y * dt
    return v_cmd


def move_carrots_reference(v_ff: np.ndarray, aim: np.ndarray, carrot: np.ndarray,
                           v_sep: np.ndarray, active: np.ndarray, k_pull: float, v_max: float,
                           dt: float) -> np.ndarray:
    """numpy reference of :func:`move_carrots`: pull towards the aim at ``k_pull`` 1/s plus the
    feed-forward and the separation push, horizontal speed limited to ``v_max`` m/s, stopped
    for the members not running, integrated over ``dt`` s; altitude set to the aim's."""
    v_cmd = v_ff + k_pull * (aim - carrot) + v_sep
    v_cmd[:, 2] = 0.0
    speed = np.linalg.norm(v_cmd[:, :2], axis=1)
    scale = np.minimum(1.0, v_max / np.maximum(speed, 1e-12))
    v_cmd[:, :2] *= scale[:, None]
    v_cmd[~active] = 0.0
    carrot[:, :2] += v_cmd[:, :2] * dt
    carrot[:, 2] = aim[:, 2]
    return v_cmd


@numba.njit(cache=True, nogil=True, fastmath=False)
def follower_refs(ws: np.ndarray, rotated: np.ndarray, w_radps: float, alpha_radps2: float,
                  ref_p_W: np.ndarray, ref_v_W: np.ndarray, ref_a_W: np.ndarray, age_s: float,
                  altitude_m: float, off_B: np.ndarray, aim: np.ndarray, v_ff: np.ndarray,
                  a_ff: np.ndarray) -> None:
    """Followers' aims, feed-forward velocities and accelerations from their slots (see
    :func:`follower_refs_reference`), written into rows ``ws`` of ``aim``, ``v_ff``, ``a_ff``.

    Args:
        ws: The followers, (k,).
        rotated: Their offsets, rates and accelerations relative to the leader's slot, rotated
            to the world, stacked, (3 k, 3).
        w_radps, alpha_radps2: Turn rate and angular acceleration of the formation frame.
        ref_p_W, ref_v_W, ref_a_W: The leader's reference (3,) each (zeros for no a).
        age_s: Age of the leader's message, s.
        altitude_m: Mission altitude, m.
        off_B: Every member's slot offset, (N, 3) m (its z is added to the altitude).
    """
    k = ws.shape[0]
    w2 = 2.0 * w_radps
    ww = w_radps * w_radps
    rl0 = ref_p_W[0] + ref_v_W[0] * age_s
    rl1 = ref_p_W[1] + ref_v_W[1] * age_s
    for m in range(k):
        i = ws[m]
        o0, o1 = rotated[m, 0], rotated[m, 1]
        r0, r1, r2 = rotated[k + m, 0], rotated[k + m, 1], rotated[k + m, 2]
        c0, c1, c2 = rotated[2 * k + m, 0], rotated[2 * k + m, 1], rotated[2 * k + m, 2]
        aim[i, 0] = rl0 + o0
        aim[i, 1] = rl1 + o1
        aim[i, 2] = altitude_m + off_B[i, 2]
        v_ff[i, 0] = ref_v_W[0] + (r0 + w_radps * -o1)
        v_ff[i, 1] = ref_v_W[1] + (r1 + w_radps * o0)
        v_ff[i, 2] = ref_v_W[2] + r2
        a_ff[i, 0] = ref_a_W[0] + (((c0 + w2 * -r1) + alpha_radps2 * -o1) - ww * o0)
        a_ff[i, 1] = ref_a_W[1] + (((c1 + w2 * r0) + alpha_radps2 * o0) - ww * o1)
        a_ff[i, 2] = ref_a_W[2] + c2


def rotate_stacked(rel_B: np.ndarray, heading_rad: float) -> np.ndarray:
    """Rows of (3 k, 3) leader-frame vectors rotated to the world by ``heading_rad`` (the
    product of :func:`mjquad.team.formation.frame_motion`)."""
    global _LAST_RT
    last = _LAST_RT  # one read: safe with threads
    if last[0] != heading_rad:
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        last = _LAST_RT = (heading_rad,
                           np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]))
    return rel_B @ last[1]


_LAST_RT: tuple = (None, None)  # the last heading and its matrix (headings repeat)


def follower_refs_reference(ws: np.ndarray, rel: np.ndarray, heading_rad: float,
                            w_radps: float, alpha_radps2: float, ref_p_W: np.ndarray,
                            ref_v_W: np.ndarray, ref_a_W: np.ndarray | None, age_s: float,
                            altitude_m: float, off_B: np.ndarray, aim: np.ndarray,
                            v_ff: np.ndarray, a_ff: np.ndarray) -> None:
    """numpy reference of :func:`follower_refs` (what the leader-follower did before): the
    slots relative to the leader's, ``rel`` (3, k, 3) (offset, rate, acceleration), through
    the turning frame (:func:`~mjquad.team.formation.frame_motion`), about the leader's
    reference extrapolated over the message's age."""
    from mjquad.team import formation as fm

    rel_W, vel_W, acc_W = fm.frame_motion(rel[0], rel[1], rel[2], heading_rad, w_radps,
                                          alpha_radps2)
    r_L = ref_p_W + ref_v_W * age_s
    aim[ws] = r_L + rel_W
    aim[ws, 2] = altitude_m + off_B[ws, 2]
    v_ff[ws] = ref_v_W + vel_W
    a_ff[ws] = acc_W if ref_a_W is None else ref_a_W + acc_W


_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


@numba.njit(cache=True, nogil=True, fastmath=False)
def _mix(x: np.uint64) -> np.uint64:
    x = (x ^ (x >> _S30)) * _M1
    x = (x ^ (x >> _S27)) * _M2
    return x ^ (x >> _S31)


@numba.njit(cache=True, nogil=True, fastmath=False)
def uniform_draw(key: np.uint64, message: int, sender: int, receiver: int) -> float:
    """One of :func:`mjquad.team.radio.uniform_draws` (the same bits)."""
    x = _mix(key + np.uint64(message) * _GOLDEN)
    x = _mix(x ^ np.uint64(sender))
    x = _mix(x ^ (np.uint64(receiver) * _GOLDEN))
    return float(x >> _S11) * (1.0 / 9007199254740992.0)


@numba.njit(cache=True, nogil=True, fastmath=False)
def lossy_stamps(receivers: np.ndarray, senders: np.ndarray, calls: int, delay: int,
                 window: int, key: np.uint64, loss: float, ring_t: np.ndarray,
                 ring_send: np.ndarray, t_now: float) -> tuple[np.ndarray, np.ndarray]:
    """For each (receiver, sender) link, the newest delivered message not lost on it: (its
    stamp s (-inf if none in the window; ``t_now`` for a member's own), its ring slot or -1);
    the numpy reference is ``Radio.lossy_stamps_reference``."""
    m = receivers.shape[0]
    out_t = np.full(m, -np.inf)
    out_slot = np.full(m, -1)
    oldest = max(calls - window + 1, 0)
    for q in range(m):
        r, s = receivers[q], senders[q]
        if r == s:
            out_t[q] = t_now
            continue
        msg = calls - delay
        while msg >= max(oldest, 1):
            k = msg % window
            if ring_send[k, s] and uniform_draw(key, msg, s, r) >= loss:
                out_t[q] = ring_t[k]
                out_slot[q] = k
                break
            msg -= 1
        if out_slot[q] < 0 and oldest == 0:  # the handshake: heard by everyone at once
            out_t[q] = ring_t[0]
            out_slot[q] = 0
    return out_t, out_slot


_WARM = False


def warm_up() -> None:
    """Compiles (first process on a machine) or loads (numba's cache) every kernel, once per
    process: called at construction, so that no control step pays it."""
    global _WARM
    if _WARM:
        return
    z, ones = np.zeros((2, 3)), np.ones(2, dtype=bool)
    idx = np.zeros(1, dtype=np.int64)
    separation_sum(2, idx, np.ones((1, 3)), np.ones(1), 1.0, 1.0)
    separation_brute(z, z, ones, ones, 1.0, 1.0)
    separation_pairs(2, idx, z, np.ones((1, 3)), 1.0, 1.0)
    move_carrots(z, z, z.copy(), z, ones, 1.0, 1.0, 0.01)
    follower_refs(idx, np.zeros((3, 3)), 0.0, 0.0, np.zeros(3), np.zeros(3), np.zeros(3), 0.0,
                  0.0, z, z.copy(), z.copy(), z.copy())
    lossy_stamps(idx, idx + 1, 1, 0, 2, np.uint64(1), 0.5, np.zeros(2), np.ones((2, 2), bool),
                 0.0)
    _WARM = True
