"""Compiled kernels of the guidance layer's common-case step (numba, ``cache=True``, ``nogil``).

* :func:`exchange_loss_free`: one loss-free step of :class:`~mjquad.team.radio.Radio` (ring,
  delivery, own state, who is alive); the numpy reference is ``Radio._exchange_numpy``;
* :func:`separation_grid`: the Reynolds separation of :func:`~mjquad.team.kernels.separation_brute`
  from the neighbours in a uniform grid of horizontal cells (O(N) for a spread-out team), the
  same sums in the same order;
* :func:`team_step`: followers' aims, separation, rate-limited references and ideal slots of the
  whole team in one call (:mod:`mjquad.team.fast_path`); the numpy reference is
  :func:`team_step_reference`.

As in :mod:`mjquad.team.kernels`, every expression is evaluated in the reference's order without
fast-math, and nothing transcendental but ``sqrt`` is computed here (rotations come in already
applied, by numpy).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from mjquad.team import formation as fm
from mjquad.team.kernels import (
    add_push,
    follower_refs,
    move_carrots,
    move_carrots_reference,
    separation_brute,
)

#: Largest |coordinate| / cell size the grid handles (beyond it, brute force): keeps the cell
#: keys within int64 and the cell of a point exact to far better than the cell's widening.
_GRID_LIMIT = 1e9
_GRID_WIDEN = 1e-6  # relative widening of the cells over the reach (rounding of x / h)
#: Row vectors times these: z x v, and v without its z (as in formation.frame_motion).
_Z_CROSS = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
_HORIZONTAL = np.diag([1.0, 1.0, 0.0])


@numba.njit(cache=True, nogil=True, fastmath=False)
def exchange_loss_free(calls: int, delay: int, window: int, ring_t: np.ndarray,
                       ring_p: np.ndarray, ring_v: np.ndarray, ring_send: np.ndarray,
                       t_s: float, p_W: np.ndarray, v_W: np.ndarray, sending: np.ndarray,
                       stamp_s: np.ndarray, heard_p_W: np.ndarray, heard_v_W: np.ndarray,
                       own_p_W: np.ndarray, own_v_W: np.ndarray, alive_by_s: float,
                       alive: np.ndarray) -> tuple[bool, bool]:
    """One loss-free step of the radio, in place: message ``calls`` (sent at ``t_s``) goes into
    the delay line of ``window`` messages (none with ``window`` 1: heard at once), the one sent
    ``delay`` steps ago is delivered to every receiver, every member hears itself.

    Writes ``alive`` (N,) bool: each sender's newest delivered message is at most
    ``alive_by_s`` old. Returns (whether every member sends, whether every sender is alive).
    """
    n = p_W.shape[0]
    if window == 1:
        for j in range(n):
            if sending[j]:
                stamp_s[j] = t_s
                for c in range(3):
                    heard_p_W[j, c] = p_W[j, c]
                    heard_v_W[j, c] = v_W[j, c]
    else:
        k = calls % window
        ring_t[k] = t_s
        for j in range(n):
            ring_send[k, j] = sending[j]
            for c in range(3):
                ring_p[k, j, c] = p_W[j, c]
                ring_v[k, j, c] = v_W[j, c]
        due = calls - delay
        if due >= 1:
            kd = due % window
            t_due = ring_t[kd]
            for j in range(n):
                if ring_send[kd, j]:
                    stamp_s[j] = t_due
                    for c in range(3):
                        heard_p_W[j, c] = ring_p[kd, j, c]
                        heard_v_W[j, c] = ring_v[kd, j, c]
    all_sending = all_alive = True
    for j in range(n):
        for c in range(3):
            own_p_W[j, c] = p_W[j, c]
            own_v_W[j, c] = v_W[j, c]
        alive[j] = (t_s - stamp_s[j]) <= alive_by_s
        all_alive = all_alive and alive[j]
        all_sending = all_sending and sending[j]
    return all_sending, all_alive


@numba.njit(cache=True, nogil=True, fastmath=False)
def _first_at_least(a: np.ndarray, v: int) -> int:
    """Index of the first element of ascending ``a`` that is >= ``v`` (len(a) if none)."""
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True, nogil=True, fastmath=False)
def separation_grid(own_W: np.ndarray, heard_W: np.ndarray, receivers: np.ndarray,
                    alive: np.ndarray, radius_m: float, gain_per_s: float) -> np.ndarray:
    """:func:`~mjquad.team.kernels.separation_brute` with the neighbours from a grid, (N, 3) m/s.

    The alive senders are binned by horizontal cell (side slightly over ``radius_m``, so a pair
    closer than it lies in neighbouring cells); each receiver takes the senders of the 3 x 3
    cells around its own, in ascending index, with the brute force's test and sum: the same
    result to the last bit. Non-finite or huge coordinates fall back to brute force.
    """
    n = own_W.shape[0]
    h = radius_m * (1.0 + _GRID_WIDEN)
    ok = h > 0.0
    for j in range(n):
        if not ok:
            break
        if alive[j] and not (abs(heard_W[j, 0] / h) < _GRID_LIMIT
                             and abs(heard_W[j, 1] / h) < _GRID_LIMIT):
            ok = False
        if receivers[j] and not (abs(own_W[j, 0] / h) < _GRID_LIMIT
                                 and abs(own_W[j, 1] / h) < _GRID_LIMIT):
            ok = False
    if not ok:
        return separation_brute(own_W, heard_W, receivers, alive, radius_m, gain_per_s)
    senders = np.flatnonzero(alive)
    m = senders.shape[0]
    sx = np.empty(m, dtype=np.int64)
    sy = np.empty(m, dtype=np.int64)
    rx = np.empty(n, dtype=np.int64)
    ry = np.empty(n, dtype=np.int64)
    x_lo = y_lo = np.int64(2**62)
    y_hi = -np.int64(2**62)
    for q in range(m):
        j = senders[q]
        sx[q] = np.int64(math.floor(heard_W[j, 0] / h))
        sy[q] = np.int64(math.floor(heard_W[j, 1] / h))
        x_lo, y_lo, y_hi = min(x_lo, sx[q]), min(y_lo, sy[q]), max(y_hi, sy[q])
    for i in range(n):
        if receivers[i]:
            rx[i] = np.int64(math.floor(own_W[i, 0] / h))
            ry[i] = np.int64(math.floor(own_W[i, 1] / h))
            x_lo, y_lo, y_hi = min(x_lo, rx[i]), min(y_lo, ry[i]), max(y_hi, ry[i])
    width = y_hi - y_lo + 3  # cell (x, y) -> (x - x_lo) * width + (y - y_lo + 1)
    keys = np.empty(m, dtype=np.int64)
    for q in range(m):
        keys[q] = (sx[q] - x_lo) * width + (sy[q] - y_lo + 1)
    order = np.argsort(keys)  # (within a cell any order: the candidates are sorted below)
    sorted_keys = keys[order]
    r2 = radius_m * radius_m
    v = np.zeros((n, 3))
    near = np.empty(m, dtype=np.int64)
    for i in range(n):
        if not receivers[i]:
            continue
        cnt = 0
        for dx in range(-1, 2):
            base = (rx[i] + dx - x_lo) * width + (ry[i] - y_lo + 1)
            a = _first_at_least(sorted_keys, base - 1)
            b = _first_at_least(sorted_keys, base + 2)
            for q in range(a, b):
                near[cnt] = senders[order[q]]
                cnt += 1
        for q in range(1, cnt):  # ascending, as brute force sums them (insertion sort)
            j = near[q]
            p = q
            while p > 0 and near[p - 1] > j:
                near[p] = near[p - 1]
                p -= 1
            near[p] = j
        for q in range(cnt):
            j = near[q]
            if j == i:
                continue
            add_push(v, i, own_W, heard_W, j, r2, radius_m, gain_per_s)
    return v


@numba.njit(cache=True, nogil=True, fastmath=False)
def team_step(leader: int, lead_p_W: np.ndarray, lead_v_W: np.ndarray, rotated: np.ndarray,
              w_radps: float, alpha_radps2: float, ref_p_W: np.ndarray, ref_v_W: np.ndarray,
              ref_a_W: np.ndarray, age_s: float, altitude_m: float, off_B: np.ndarray,
              own_W: np.ndarray, heard_W: np.ndarray, alive: np.ndarray, r_sep_m: float,
              k_sep_per_s: float, grid: bool, carrot: np.ndarray, active: np.ndarray,
              k_pull: float, v_max_mps: float, dt_s: float, p_true_W: np.ndarray,
              ideal_B: np.ndarray, ideal_off_B: np.ndarray, yaw_rad: float, out: np.ndarray,
              yaw_out: np.ndarray) -> None:
    """The common-case step of the whole team (see :func:`team_step_reference`).

    The leader (slot 0 at the mission point) aims at ``lead_p_W`` with feed-forward
    ``lead_v_W``; every other member, ascending, at its slot of the leader's delivered message
    (:func:`~mjquad.team.kernels.follower_refs`: ``rotated`` (3 (N - 1), 3), the frame's rates,
    the message's reference and age, ``off_B`` its slots); plus the separation pushes from the
    radio's view (``own_W``, ``heard_W``, ``alive``; by grid or brute force), the rate-limited
    move of ``carrot`` (in place) and the ideal slots about the true leader position
    (``ideal_B`` (N - 1, 3): the other members' offsets from the leader's slot rotated to the
    world; ``ideal_off_B``: the leader's current table's offsets, for their z).

    Writes ``out`` (5, N, 3): the reference positions m, their velocities m/s, accelerations
    m/s^2 with z zeroed, the feed-forward velocities m/s, the ideal slots m; and ``yaw_out``
    (N,): the yaw references, rad (``team_step_reference`` returns the six).
    """
    n = carrot.shape[0]
    aim = np.empty((n, 3))
    v_ff = np.zeros((n, 3))
    a_ff = np.zeros((n, 3))
    ws = np.empty(n - 1, dtype=np.int64)
    for m in range(n - 1):
        ws[m] = m if m < leader else m + 1
    for c in range(3):
        aim[leader, c] = lead_p_W[c]
        v_ff[leader, c] = lead_v_W[c]
    follower_refs(ws, rotated, w_radps, alpha_radps2, ref_p_W, ref_v_W, ref_a_W, age_s,
                  altitude_m, off_B, aim, v_ff, a_ff)
    if n <= 1:
        v_sep = np.zeros((n, 3))
    elif grid:
        v_sep = separation_grid(own_W, heard_W, active, alive, r_sep_m, k_sep_per_s)
    else:
        v_sep = separation_brute(own_W, heard_W, active, alive, r_sep_m, k_sep_per_s)
    v_cmd = move_carrots(v_ff, aim, carrot, v_sep, active, k_pull, v_max_mps, dt_s)
    for i in range(n):
        a_ff[i, 2] = 0.0
    for i in range(n):
        yaw_out[i] = yaw_rad
        for c in range(3):
            out[0, i, c] = carrot[i, c]
            out[1, i, c] = v_cmd[i, c]
            out[2, i, c] = a_ff[i, c]
            out[3, i, c] = v_ff[i, c]
            out[4, i, c] = p_true_W[i, c]
    for m in range(n - 1):
        i = ws[m]
        out[4, i, 0] = p_true_W[leader, 0] + ideal_B[m, 0]
        out[4, i, 1] = p_true_W[leader, 1] + ideal_B[m, 1]
        out[4, i, 2] = altitude_m + ideal_off_B[i, 2]


def team_step_reference(leader: int, lead_p_W: np.ndarray, lead_v_W: np.ndarray,
                        rotated: np.ndarray, w_radps: float, alpha_radps2: float,
                        ref_p_W: np.ndarray, ref_v_W: np.ndarray, ref_a_W: np.ndarray,
                        age_s: float, altitude_m: float, off_B: np.ndarray, own_W: np.ndarray,
                        heard_W: np.ndarray, alive: np.ndarray, r_sep_m: float,
                        k_sep_per_s: float, grid: bool, carrot: np.ndarray, active: np.ndarray,
                        k_pull: float, v_max_mps: float, dt_s: float, p_true_W: np.ndarray,
                        ideal_B: np.ndarray, ideal_off_B: np.ndarray, yaw_rad: float
                        ) -> tuple[np.ndarray, ...]:
    """numpy reference of :func:`team_step` (the same arguments; ``grid`` is ignored): the
    turning-frame terms as :func:`~mjquad.team.formation.frame_motion` has them, the dense
    separation :func:`~mjquad.team.formation.separation_push`."""
    n = len(carrot)
    ws = np.delete(np.arange(n), leader)
    k = len(ws)
    aim, v_ff, a_ff = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    aim[leader], v_ff[leader] = lead_p_W, lead_v_W
    o, r, c = rotated[:k], rotated[k:2 * k], rotated[2 * k:]
    zo = o @ _Z_CROSS
    aim[ws] = ref_p_W + ref_v_W * age_s + o
    aim[ws, 2] = altitude_m + off_B[ws, 2]
    v_ff[ws] = ref_v_W + (r + w_radps * zo)
    a_ff[ws] = ref_a_W + (c + (2.0 * w_radps) * (r @ _Z_CROSS) + alpha_radps2 * zo
                          - (w_radps * w_radps) * (o @ _HORIZONTAL))
    view = np.broadcast_to(heard_W[None], (n, n, 3)).copy()
    view[np.arange(n), np.arange(n)] = own_W
    v_sep = fm.separation_push(view, active[:, None] & alive[None, :], r_sep_m, k_sep_per_s)
    v_cmd = move_carrots_reference(v_ff, aim, carrot, v_sep, active, k_pull, v_max_mps, dt_s)
    a_ff[:, 2] = 0.0
    slot = p_true_W.copy()
    slot[ws] = p_true_W[leader] + ideal_B
    slot[ws, 2] = altitude_m + ideal_off_B[ws, 2]
    return carrot.copy(), v_cmd, a_ff, v_ff, slot, np.full(n, yaw_rad)


_WARM = False


def warm_up() -> None:
    """Compiles or loads every kernel here once per process (called at construction)."""
    global _WARM
    if _WARM:
        return
    z, ones = np.zeros((2, 3)), np.ones(2, dtype=bool)
    # A flight passes the team state as views of MuJoCo's qpos / qvel rows ('A' layout);
    # other callers (tests, a state built by hand) pass whole arrays ('C'): both are compiled.
    for p in (z, np.zeros((2, 7))[:, :3]):
        exchange_loss_free(1, 1, 2, np.zeros(2), np.zeros((2, 2, 3)), np.zeros((2, 2, 3)),
                           np.ones((2, 2), bool), 0.0, p, p, ones, np.zeros(2), z.copy(),
                           z.copy(), z.copy(), z.copy(), 0.5, ones.copy())
        team_step(0, np.zeros(3), np.zeros(3), np.zeros((3, 3)), 0.0, 0.0, np.zeros(3),
                  np.zeros(3), np.zeros(3), 0.0, 0.0, z, z, z, ones, 1.0, 1.0, True, z.copy(),
                  ones, 1.0, 1.0, 0.01, p, np.zeros((1, 3)), z, 0.0, np.zeros((5, 2, 3)),
                  np.zeros(2))
    separation_grid(z, z, ones, ones, 1.0, 1.0)
    _WARM = True
