"""What the team's formation logic exchanges: the plan, the leader's slot table and messages.

Offsets are in the formation (leader) frame: x forward along the course, y left, z up.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from mjquad.team import formation as fm


@dataclass(frozen=True)
class Plan:
    """The formation part of a scenario.

    Attributes:
        shape: Initial shape (:data:`mjquad.team.formation.SHAPES`).
        spacing_m: Shape scale, m.
        custom_m: Offsets for ``custom``, (N, 3) m, or None.
        schedule: (at_s, shape) reconfigurations, in time order.
        max_speed_mps: Limit on each reference's horizontal speed.
        separation_m: Radius inside which neighbours repel each other.
        turn_rate_radps: Limit on how fast the formation frame turns at path corners.
    """

    shape: str
    spacing_m: float
    custom_m: np.ndarray | None = None
    schedule: tuple[tuple[float, str], ...] = ()
    max_speed_mps: float = 5.0
    separation_m: float = 4.0
    turn_rate_radps: float = 0.3


@dataclass
class SlotTable:
    """Who sits where, and the transition in progress (not changed once published)."""

    leader: int
    shape: str
    members: tuple[int, ...]
    old_B: dict[int, np.ndarray] = field(default_factory=dict)
    new_B: dict[int, np.ndarray] = field(default_factory=dict)
    t0_s: float = 0.0
    t1_s: float = 0.0

    def offset_B(self, drone: int, t_s: float) -> np.ndarray | None:
        """The drone's offset in the leader frame at ``t_s`` (None if it has no slot)."""
        if drone not in self.new_B:
            return None
        span = self.t1_s - self.t0_s
        s = 1.0 if span <= 0 else float(fm.min_jerk((t_s - self.t0_s) / span))
        return (1.0 - s) * self.old_B[drone] + s * self.new_B[drone]

    def offset_rate_B(self, drone: int, t_s: float) -> np.ndarray:
        """d/dt of :meth:`offset_B`, leader frame, m/s (zero outside the transition)."""
        span = self.t1_s - self.t0_s
        if drone not in self.new_B or span <= 0 or not self.t0_s <= t_s <= self.t1_s:
            return np.zeros(3)
        return (self.new_B[drone] - self.old_B[drone]) * float(fm.min_jerk_rate(
            (t_s - self.t0_s) / span)) / span

    def arrays(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(has_slot (n,), old (n, 3), new (n, 3)) for vectorised use; cached."""
        cached = getattr(self, "_arrays", None)
        if cached is None or len(cached[0]) != n:
            has = np.zeros(n, dtype=bool)
            old, new = np.zeros((n, 3)), np.zeros((n, 3))
            for j, o in self.new_B.items():
                has[j], new[j], old[j] = True, o, self.old_B[j]
            cached = (has, old, new)
            self._arrays = cached
            both = np.concatenate([old[has], new[has]])
            self._half_width = float(np.abs(both[:, 1]).max()) if len(both) else 0.0
            self._reach = float(np.linalg.norm(new[has][:, :2], axis=1).max()) if has.any() \
                else 0.0
        return cached

    def half_width(self, n: int) -> float:
        """Largest lateral slot offset during the transition, m."""
        self.arrays(n)
        return self._half_width

    def reach(self, n: int) -> float:
        """Largest horizontal distance of a target slot from the leader's, m."""
        self.arrays(n)
        return self._reach

    def blend(self, t_s: float) -> tuple[float, float]:
        """(s, ds/dt) of the transition at ``t_s``."""
        span = self.t1_s - self.t0_s
        if span <= 0:
            return 1.0, 0.0
        x = (t_s - self.t0_s) / span
        rate = float(fm.min_jerk_rate(x)) / span if 0.0 <= x <= 1.0 else 0.0
        return float(fm.min_jerk(x)), rate


@dataclass(frozen=True)
class LeaderMsg:
    """The leader's broadcast beyond its state: slot table, formation heading and its intent.

    Attributes:
        t_s: When it was composed, s.
        table: The slot table in force.
        heading_rad: Heading of the formation frame.
        ref_p_W: The leader's own reference (where slot 0 is), (3,) m.
        ref_v_W: Its velocity, (3,) m/s: the followers' velocity matching term.
        turn_rate_radps: How fast the formation frame is turning, rad/s.
    """

    t_s: float
    table: SlotTable
    heading_rad: float
    ref_p_W: np.ndarray
    ref_v_W: np.ndarray
    turn_rate_radps: float = 0.0


class Broadcast(NamedTuple):
    """One member's radio payload besides its state."""

    lead: LeaderMsg | None  # present while the member leads
    hits: np.ndarray | None  # its latest ray hits, (k, 3), on the steps it scanned
