"""Formation shapes (slot offsets in the leader's frame) and optimal slot assignment.

Offsets are in the leader's horizontal frame: x forward (along its course), y to its left,
z up; slot 0 is the leader's own (the origin). Shapes scale with ``spacing_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import permutations

import numpy as np
from scipy.optimize import linear_sum_assignment

from mjquad import validate

SHAPES = ("line", "column", "wedge", "diamond", "box", "custom")


class FormationError(ValueError):
    """A shape that cannot hold the requested team size, or bad custom offsets."""


def slots(shape: str, n: int, spacing_m: float,
          custom_m: np.ndarray | None = None) -> np.ndarray:
    """Slot offsets of a formation, (n, 3) m, slot 0 = (0, 0, 0) for the leader.

    Shapes: ``line`` abreast (alternating left/right of the leader), ``column`` in file behind
    it, ``wedge`` a V opening backwards, ``diamond`` (n = 4: leader ahead, two wings, one
    astern), ``box`` a rows x cols grid behind the leader (n = rows * cols, both >= 2),
    ``custom`` the given offsets (leader's first).

    Raises:
        FormationError: naming the shape and the size it cannot hold.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise FormationError(f"formation needs an integer number of drones >= 1, got {n!r}")
    if isinstance(spacing_m, bool) or not isinstance(spacing_m, int | float | np.number) \
            or not 0 < spacing_m < np.inf:
        raise FormationError(f"formation spacing_m must be a finite number > 0, got "
                             f"{spacing_m!r}")
    s = float(spacing_m)
    k = np.arange(1, n)
    side = np.where(k % 2 == 1, 1.0, -1.0)  # left, right, left, ...
    rank = (k + 1) // 2
    out = np.zeros((n, 3))
    if shape == "line":
        out[1:, 1] = side * rank * s
    elif shape == "column":
        out[1:, 0] = -k * s
    elif shape == "wedge":
        out[1:, 0] = -rank * s * np.cos(np.pi / 4)  # arms at +-45 deg, r * spacing apart
        out[1:, 1] = side * rank * s * np.sin(np.pi / 4)
    elif shape == "diamond":
        if n != 4:
            raise FormationError(f"formation 'diamond' holds exactly 4 drones, got {n}")
        out[1:] = [[-s, s, 0], [-s, -s, 0], [-2 * s, 0, 0]]
    elif shape == "box":
        rows = _box_rows(n)
        cols = n // rows
        r, c = np.divmod(np.arange(n), cols)
        out[:, 0] = -r * s
        out[:, 1] = (c - (cols - 1) / 2) * s
        out -= out[0]  # the leader at the front-left corner is the origin
    elif shape == "custom":
        if custom_m is None or len(custom_m) != n:
            got = 0 if custom_m is None else len(custom_m)
            raise FormationError(f"formation 'custom' needs {n} offsets, got {got}")
        out = np.asarray(custom_m, dtype=float).copy()
        if out.shape != (n, 3) or not np.isfinite(out).all():
            raise FormationError(f"formation 'custom' needs {n} finite (x, y, z) offsets, got "
                                 f"shape {out.shape}: {out.tolist()!r:.60}")
        out -= out[0]
    else:
        raise FormationError(f"unknown formation {shape!r} (known: {', '.join(SHAPES)})")
    return out


def _box_rows(n: int) -> int:
    """Rows of the most square rows x cols grid with both >= 2 (raises if none)."""
    for rows in range(int(np.sqrt(n)), 1, -1):
        if n % rows == 0 and n // rows >= 2:
            return rows
    raise FormationError(f"formation 'box' needs n = rows x cols with rows, cols >= 2, got {n}")


def admits(shape: str, n: int) -> bool:
    """Whether ``shape`` can hold ``n`` drones."""
    try:
        slots(shape, n, 1.0, np.zeros((n, 3)) if shape == "custom" else None)
    except FormationError:
        return False
    return True


def rotate(offsets: np.ndarray, heading_rad: float) -> np.ndarray:
    """Offsets from the leader frame to the world frame (rotation about z), (n, 3)."""
    return offsets @ _rotation(heading_rad).T


def _rotation(heading_rad: float) -> np.ndarray:
    """Rotation about z by ``heading_rad``, (3, 3); the last one is kept (headings repeat)."""
    global _LAST_ROTATION
    last = _LAST_ROTATION  # one read: safe with threads
    if last[0] != heading_rad:
        c, s = np.cos(heading_rad), np.sin(heading_rad)
        last = _LAST_ROTATION = (heading_rad,
                                 np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    return last[1]


_LAST_ROTATION: tuple = (None, None)


def assign(positions_W: np.ndarray, slots_W: np.ndarray) -> np.ndarray:
    """Slot index for each drone minimising the total squared travel, (m,) ints.

    Squared distance rather than distance: with it, straight synchronous transitions between
    the two slot sets never cross (Turpin, Michael, Kumar 2014, "CAPT"), which keeps a
    reconfiguration collision-free when the slots are far enough apart.

    Args:
        positions_W: Drones to place, (m, 3).
        slots_W: Free slots, (k, 3), k >= m.

    Raises:
        ValueError: for fewer slots than drones, or arrays that are not (m, 3) and (k, 3).
    """
    positions_W, slots_W = np.asarray(positions_W, float), np.asarray(slots_W, float)
    if positions_W.ndim != 2 or slots_W.ndim != 2 or positions_W.shape[1:] != slots_W.shape[1:]:
        raise ValueError(f"assign needs positions (m, 3) and slots (k, 3), got "
                         f"{positions_W.shape} and {slots_W.shape}")
    if len(slots_W) < len(positions_W):
        raise ValueError(f"assign needs at least as many slots as drones: {len(slots_W)} "
                         f"slots for {len(positions_W)} drones")
    cost = ((positions_W[:, None, :] - slots_W[None, :, :]) ** 2).sum(axis=-1)
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(len(positions_W), dtype=int)
    out[rows] = cols
    return out


def assign_brute_force(positions_W: np.ndarray, slots_W: np.ndarray) -> np.ndarray:
    """Reference implementation of :func:`assign` by enumeration (small cases only)."""
    m = len(positions_W)
    best, best_cost = None, np.inf
    for perm in permutations(range(len(slots_W)), m):
        c = float(((positions_W - slots_W[list(perm)]) ** 2).sum())
        if c < best_cost - 1e-12:
            best, best_cost = np.array(perm), c
    return best


def straight_min_distance(start: np.ndarray, goal: np.ndarray) -> float:
    """Smallest distance between two members while all blend in step from ``start`` to ``goal``.

    Every member moves on the straight line between its rows, with one common blend
    parameter (the synchronised transition); per pair, the closest approach of
    ``(1 - b) a + b g`` over b in [0, 1] has a closed form. O(m^2) numpy.

    Args:
        start: Offsets at the start, (m, 3) m.
        goal: Offsets at the end, (m, 3) m.

    Returns:
        The distance, m (inf for fewer than two members).
    """
    m = len(start)
    if m < 2:
        return float("inf")
    i, j = np.triu_indices(m, 1)
    a = start[i] - start[j]
    d = (goal[i] - goal[j]) - a
    dd = np.einsum("ij,ij->i", d, d)
    b = np.clip(-np.einsum("ij,ij->i", a, d) / np.maximum(dd, 1e-300), 0.0, 1.0)
    closest = a + b[:, None] * d
    return float(np.sqrt(np.einsum("ij,ij->i", closest, closest).min()))


def min_distance(points: np.ndarray) -> float:
    """Smallest pairwise distance of (m, 3) points, m (inf for fewer than two)."""
    return straight_min_distance(points, points)


@dataclass(frozen=True)
class Transition:
    """A planned reconfiguration in the formation frame (see :func:`plan_transition`).

    Attributes:
        knots_B: Offsets at the phase boundaries, (P + 1, m, 3) m; row 0 of each is the
            leader; ``knots_B[0]`` is the start, ``knots_B[-1]`` the target slots.
        leader_slot: Index into the shape's slots that the leader takes (0 but for a shape
            re-anchored on another slot, see :func:`plan_transition`).
        mirrored: Whether the shape was mirrored about the course (y -> -y).
        expansion: Scale of the formation during the middle phase (1: no expansion).
        min_distance_m: Guaranteed smallest distance between two offsets throughout, m.
    """

    knots_B: np.ndarray
    leader_slot: int
    mirrored: bool
    expansion: float
    min_distance_m: float


def plan_transition(start_B: np.ndarray, shape_B: np.ndarray, guard_m: float) -> Transition:
    """Slots and a collision-free synchronised path from ``start_B`` to a shape.

    Every transition keeps any two members at least ``want = min(guard_m, D_start, D_target)``
    apart (D: the smallest distance within a set). Members move in step on straight lines
    (one min-jerk blend); if their closest approach d is below ``want``, the formation first
    expands about the leader by ``want / d``, transits at that scale and contracts: scaling
    multiplies every pairwise distance, so no phase comes closer than ``want``.

    Straight synchronised transitions under a squared-travel assignment keep every pair at
    least ``min(D_start, D_target) / sqrt(2)`` apart (CAPT, Turpin et al. 2014), so at most a
    sqrt(2) expansion, but only if no swap of two targets lowers the cost, for every pair.
    Holding the leader at slot 0 breaks that for leader-follower pairs: a line that loses a
    member beside the leader re-fills by sending a follower straight through the leader. So:

    1. the leader keeps slot 0 of the shape or of its mirror image (y -> -y), the followers
       take the others by squared travel; of the two that keep CAPT's bound, the one with no
       expansion, else the smaller one, else the cheaper;
    2. if neither keeps it, every member, the leader included, is assigned (then CAPT holds
       for every pair), and the shape is translated so that the leader's slot lies at the
       origin (the leader stays on the path; a common translation changes no distance).

    Args:
        start_B: Current offsets of the members, (m, 3) m, row 0 the leader.
        shape_B: The new shape's slots, (m, 3) m, row 0 the origin (:func:`slots`).
        guard_m: Distance the transition should keep between any two members, m.

    Raises:
        ValueError: for offsets that are not both (m, 3) and finite, or a guard that is not
            a finite distance >= 0.
    """
    m = len(start_B)
    start_B, shape_B = np.asarray(start_B, dtype=float), np.asarray(shape_B, dtype=float)
    if start_B.shape != (m, 3) or shape_B.shape != (m, 3) \
            or not (np.isfinite(start_B).all() and np.isfinite(shape_B).all()):
        raise ValueError(f"plan_transition needs the members' offsets and the shape's slots, "
                         f"both (m, 3) and finite: got {start_B.shape} and {shape_B.shape}")
    validate.number("plan_transition guard_m", guard_m, lo=0.0, finite=False)  # (inf: all)
    bound = min(min_distance(start_B), min_distance(shape_B))
    want = min(guard_m, bound)

    def scored(goal: np.ndarray, k_slot: int, mirrored: bool) -> tuple:
        d = straight_min_distance(start_B, goal)
        scale = 1.0 if d >= want * (1 - 1e-9) else (want / d if d > 0 else np.inf)
        cost = float(((start_B - goal) ** 2).sum())
        capt = d >= bound / np.sqrt(2.0) * (1 - 1e-9)
        return (not capt, scale > 1.0, round(scale, 9), round(cost, 6), mirrored), d, scale, \
            goal, k_slot

    options = []
    for mirrored in (False, True):
        S = shape_B * np.array([1.0, -1.0, 1.0]) if mirrored else shape_B
        goal = S.copy()
        if m > 1:
            goal[1:] = S[1:][assign(start_B[1:], S[1:])]
        options.append(scored(goal, 0, mirrored))
    key, d, scale, goal, k_slot = min(options, key=lambda o: o[0])
    if key[0]:
        idx = assign(start_B, shape_B)
        key, d, scale, goal, k_slot = scored(shape_B[idx] - shape_B[idx[0]], int(idx[0]), False)
    mirrored = key[-1]
    if scale <= 1.0:
        knots = np.stack([start_B, goal])
    else:
        lead = start_B[0]
        knots = np.stack([start_B, lead + scale * (start_B - lead), scale * goal, goal])
    return Transition(knots, k_slot, mirrored, scale, min(want, scale * d))


def min_jerk_rate(s: np.ndarray | float) -> np.ndarray:
    """Derivative of :func:`min_jerk` with respect to s: 30 s^2 (1 - s)^2."""
    s = np.clip(s, 0.0, 1.0)
    return 30.0 * s**2 * (1.0 - s) ** 2


def separation_push(heard_W: np.ndarray, alive: np.ndarray, radius_m: float,
                    gain_per_s: float) -> np.ndarray:
    """Reynolds separation: each member's horizontal push away from the neighbours it hears
    closer than ``radius_m``, ``gain_per_s`` m/s per metre inside it, summed, (N, 3) m/s.

    The dense reference, O(N^2): the guidance finds the close pairs from its radio
    (:meth:`~mjquad.team.radio.Radio.close_pairs`) and sums them with
    :func:`separation_from_pairs`, which this calls too.

    Args:
        heard_W: Row i's view of everyone's position, (N, N, 3) m (its own on the diagonal).
        alive: Row i hears column j, (N, N) bool.
        radius_m: Reach of the push, m.
        gain_per_s: Push speed per metre of overlap, 1/s.
    """
    n = len(heard_W)
    own = heard_W[np.arange(n), np.arange(n)]
    d_vec = own[:, None, :] - heard_W
    d2 = np.einsum("ijk,ijk->ij", d_vec, d_vec)
    close = alive & (d2 < radius_m * radius_m) & (d2 > 1e-18)
    i, j = np.nonzero(close)
    return separation_from_pairs(n, i, d_vec[i, j], d2[i, j], radius_m, gain_per_s)


def separation_from_pairs(n: int, i: np.ndarray, d_vec: np.ndarray, d2: np.ndarray,
                          radius_m: float, gain_per_s: float) -> np.ndarray:
    """The separation push of :func:`separation_push` from the close pairs alone, (N, 3) m/s.

    Args:
        n: Team size.
        i: Receiver of each pair, (M,), pairs sorted by (receiver, sender) (the order of the
            sum, so that the result is the reference's to the last bit).
        d_vec: Receiver's own position minus the neighbour's as it heard it, (M, 3) m.
        d2: Its squared norm, (M,) m^2, 0 < d2 < radius_m^2.
        radius_m: Reach of the push, m.
        gain_per_s: Push speed per metre of overlap, 1/s.
    """
    v = np.zeros((n, 3))
    if len(i):
        d = np.sqrt(d2)
        np.add.at(v, i, (gain_per_s * (radius_m - d) / d)[:, None] * d_vec)
        v[:, 2] = 0.0
    return v


def turn_toward(heading_rad: float, target_rad: float, rate_radps: float, max_rate_radps: float,
                max_accel_radps2: float, dt_s: float) -> float:
    """One step of a heading that turns toward ``target_rad`` with a bounded rate and angular
    acceleration, slowing in time to stop on it (a rate that jumped would step every slot's
    velocity by its distance from the leader times the rate).

    Args:
        heading_rad: Heading now.
        target_rad: Course to turn to.
        rate_radps: Turn rate over the last step.
        max_rate_radps: Largest turn rate.
        max_accel_radps2: Largest angular acceleration.
        dt_s: Step, s.

    Returns:
        The heading after the step, rad.
    """
    step = (target_rad - heading_rad + math.pi) % (2 * math.pi) - math.pi
    dw = max_accel_radps2 * dt_s
    # The fastest rate from which braking by dw per step stops within the remaining step.
    brake = -0.5 * dw + math.sqrt(0.25 * dw * dw + 2.0 * max_accel_radps2 * abs(step))
    want = math.copysign(min(max_rate_radps, brake), step)
    w = min(max(want, rate_radps - dw), rate_radps + dw)
    if abs(step) <= abs(w) * dt_s:
        w = step / dt_s
    return heading_rad + w * dt_s


#: Peak speed and peak acceleration of a minimum-jerk blend over distance d in time T, in
#: units of d / T and d / T^2.
MIN_JERK_PEAK_SPEED = 1.875
MIN_JERK_PEAK_ACCEL = 10.0 / np.sqrt(3.0)


def phase_spans_s(knots_B: np.ndarray, peak_speed_mps: float,
                  peak_accel_mps2: float) -> list[float]:
    """Duration of each minimum-jerk phase between consecutive knots, s.

    The farthest-moving member sets it: its peak speed stays within ``peak_speed_mps`` and its
    peak acceleration within ``peak_accel_mps2``; at least 1 s per phase.

    Args:
        knots_B: Offsets at the phase boundaries, (P + 1, m, 3) m.
        peak_speed_mps: Speed budget of a slot, m/s.
        peak_accel_mps2: Acceleration budget of a slot, m/s^2.
    """
    spans = []
    for a, b in zip(knots_B[:-1], knots_B[1:], strict=True):
        travel = float(np.linalg.norm(b - a, axis=1).max())
        spans.append(max(1.0, MIN_JERK_PEAK_SPEED * travel / peak_speed_mps,
                         float(np.sqrt(MIN_JERK_PEAK_ACCEL * travel / peak_accel_mps2))))
    return spans


def min_jerk_acc(s: np.ndarray | float) -> np.ndarray:
    """Second derivative of :func:`min_jerk` with respect to s: 60 s - 180 s^2 + 120 s^3."""
    s = np.clip(s, 0.0, 1.0)
    return s * (60.0 - 180.0 * s + 120.0 * s**2)


def frame_motion(off_B: np.ndarray, rate_B: np.ndarray, acc_B: np.ndarray, heading_rad: float,
                 w_radps: float, alpha_radps2: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame offset, velocity and acceleration of points moving in a turning frame.

    The formation frame turns about z at ``w_radps`` with angular acceleration
    ``alpha_radps2``; each point moves in it with ``rate_B`` and ``acc_B``.

    Args:
        off_B: Offsets in the frame, (k, 3) m.
        rate_B: Their rates in the frame, (k, 3) m/s.
        acc_B: Their accelerations in the frame, (k, 3) m/s^2.
        heading_rad: The frame's heading.
        w_radps: Its turn rate.
        alpha_radps2: Its angular acceleration.

    Returns:
        (offset (k, 3) m, velocity (k, 3) m/s, acceleration (k, 3) m/s^2), world frame.
    """
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    RT = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # x_B @ RT = R x_B
    o = off_B @ RT
    r = rate_B @ RT
    zo = o @ _Z_CROSS
    vel = r + w_radps * zo
    acc = acc_B @ RT + (2.0 * w_radps) * (r @ _Z_CROSS) + alpha_radps2 * zo \
        - (w_radps * w_radps) * (o @ _HORIZONTAL)
    return o, vel, acc


#: Row vectors times these: z x v, and v without its z component.
_Z_CROSS = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
_HORIZONTAL = np.diag([1.0, 1.0, 0.0])


def min_jerk(s: np.ndarray | float) -> np.ndarray:
    """Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 of s in [0, 1] (clipped)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


#: Relative tracking allowance: how much closer two drones may come than their references, m.
#: Measured: at most 0.37 m for references less than 3 m apart, over 440 sampled missions (every
#: shape, 2-25 drones, both controllers, a turn, a reconfiguration and a failure; the worst at
#: the mission's end, where its reference stops dead); twice that, rounded.
TRACKING_ALLOWANCE_M = 0.75


def min_spacing_m(floor_m: float, message_age_s: float = 0.0, speed_mps: float = 0.0) -> float:
    """Smallest spacing whose formations stay safe, m: the closest the drones may come, plus
    the tracking allowance, plus what the radio's message age adds (a follower extrapolates the
    leader's reference over the age of its last message, and at a corner the mission's
    velocity may turn by up to twice its speed).

    Args:
        floor_m: The larger of ``safety.min_separation_m`` and two hull radii, m.
        message_age_s: Age of the leader's message a follower uses: the radio's latency plus
            one guidance period, s.
        speed_mps: The mission's cruise speed, m/s.
    """
    return floor_m + TRACKING_ALLOWANCE_M + 2.0 * speed_mps * message_age_s
