"""Formation shapes (slot offsets in the leader's frame) and optimal slot assignment.

Offsets are in the leader's horizontal frame: x forward (along its course), y to its left,
z up; slot 0 is the leader's own (the origin). Shapes scale with ``spacing_m``.
"""

from __future__ import annotations

from itertools import permutations

import numpy as np
from scipy.optimize import linear_sum_assignment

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
    if n < 1:
        raise FormationError(f"formation needs at least one drone, got {n}")
    if not spacing_m > 0:
        raise FormationError(f"formation spacing_m must be > 0, got {spacing_m!r}")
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
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return offsets @ R.T


def assign(positions_W: np.ndarray, slots_W: np.ndarray) -> np.ndarray:
    """Slot index for each drone minimising the total squared travel, (m,) ints.

    Squared distance rather than distance: with it, straight synchronous transitions between
    the two slot sets never cross (Turpin, Michael, Kumar 2014, "CAPT"), which keeps a
    reconfiguration collision-free when the slots are far enough apart.

    Args:
        positions_W: Drones to place, (m, 3).
        slots_W: Free slots, (k, 3), k >= m.
    """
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


def min_jerk_rate(s: np.ndarray | float) -> np.ndarray:
    """Derivative of :func:`min_jerk` with respect to s: 30 s^2 (1 - s)^2."""
    s = np.clip(s, 0.0, 1.0)
    return 30.0 * s**2 * (1.0 - s) ** 2


def min_jerk(s: np.ndarray | float) -> np.ndarray:
    """Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 of s in [0, 1] (clipped)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
