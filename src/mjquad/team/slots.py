"""What the team's formation logic exchanges: the plan, the leader's slot table and messages.

Offsets are in the formation (leader) frame: x forward along the course, y left, z up.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable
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
        separation_m: Reach of the Reynolds separation, m; it acts only inside the smaller
            of this and the distance two references are kept apart (the guard distance of
            :class:`~mjquad.team.leader_follower.LeaderFollower`), so it never pushes
            against the slots themselves.
        turn_rate_radps: Limit on how fast the formation frame turns at path corners.
        min_separation_m: Distance between two drones that counts as a loss of separation,
            m; None: half of ``separation_m`` (how :mod:`mjquad.sim` sets the two).
        hull_radius_m: Horizontal radius of a drone's collision hull, m.
    """

    shape: str
    spacing_m: float
    custom_m: np.ndarray | None = None
    schedule: tuple[tuple[float, str], ...] = ()
    max_speed_mps: float = 5.0
    separation_m: float = 4.0
    turn_rate_radps: float = 0.3
    min_separation_m: float | None = None
    hull_radius_m: float = 0.38

    @property
    def floor_m(self) -> float:
        """Closest two drones' centres may come: the separation limit or two hull radii, m."""
        limit = self.separation_m / 2 if self.min_separation_m is None else self.min_separation_m
        return max(limit, 2.0 * self.hull_radius_m)


@dataclass
class SlotTable:
    """Who sits where, and the transition in progress (not changed once published).

    A transition is a sequence of synchronised minimum-jerk phases through knots: one phase
    (start -> slots), or three when the formation expands to get past a close approach
    (start -> expanded start -> expanded slots -> slots, see
    :func:`mjquad.team.formation.plan_transition`).

    Attributes:
        leader: The member that published it (slot 0's owner).
        shape: The shape flown.
        members: Who has a slot, the leader first.
        knots_B: Per member, its offsets at the phase boundaries, (P + 1, 3) m, leader frame.
        knot_t_s: When each knot is reached, (P + 1,) s; the first is the transition's start.
        expansion: Scale of the middle phase (1 when there is none).
    """

    leader: int
    shape: str
    members: tuple[int, ...]
    knots_B: dict[int, np.ndarray] = field(default_factory=dict)
    knot_t_s: tuple[float, ...] = (0.0, 0.0)
    expansion: float = 1.0

    @classmethod
    def from_plan(cls, leader: int, shape: str, members: tuple[int, ...],
                  plan: fm.Transition, t0_s: float, spans_s: list[float]) -> SlotTable:
        """The table of a planned transition starting at ``t0_s`` (members in the plan's
        row order, the leader first), its phases lasting ``spans_s``."""
        table = cls(leader, shape, members, expansion=plan.expansion,
                    knot_t_s=tuple(t0_s + float(x) for x in np.cumsum([0.0, *spans_s])))
        for k, j in enumerate(members):
            table.knots_B[j] = plan.knots_B[:, k]
        return table

    def describe(self, plan: fm.Transition) -> str:
        """One line for the event log: shape, size, timing and how the plan was made."""
        how = (["mirrored"] if plan.mirrored else []) \
            + ([f"re-anchored on slot {plan.leader_slot}"] if plan.leader_slot else []) \
            + ([f"expanding x{plan.expansion:.2f} to keep {plan.min_distance_m:.2f} m"]
               if plan.expansion > 1.0 else [])
        extra = f" ({', '.join(how)})" if how else ""
        return (f"'{self.shape}' with {len(self.members)} members, transition "
                f"{self.t1_s - self.t0_s:.1f} s (until {self.t1_s:.1f} s){extra}")

    @property
    def t0_s(self) -> float:
        """Start of the transition, s."""
        return self.knot_t_s[0]

    @property
    def t1_s(self) -> float:
        """End of the transition, s."""
        return self.knot_t_s[-1]

    def has(self, drone: int) -> bool:
        """Whether ``drone`` has a slot."""
        return drone in self.knots_B

    def target_B(self, drone: int) -> np.ndarray:
        """The drone's slot once the transition is over, (3,) m."""
        return self.knots_B[drone][-1]

    def offset_B(self, drone: int, t_s: float) -> np.ndarray | None:
        """The drone's offset in the leader frame at ``t_s`` (None if it has no slot)."""
        if drone not in self.knots_B:
            return None
        p, s, _, _ = self._phase(t_s)
        k = self.knots_B[drone]
        return (1.0 - s) * k[p] + s * k[p + 1]

    def _phase(self, t_s: float) -> tuple[int, float, float, float]:
        """(phase index, min-jerk blend s, ds/dt in 1/s, d2s/dt2 in 1/s^2) at ``t_s``."""
        times = self.knot_t_s
        p = min(max(bisect.bisect_right(times, t_s) - 1, 0), len(times) - 2)
        span = times[p + 1] - times[p]
        if span <= 0:
            return p, 1.0, 0.0, 0.0
        x = (t_s - times[p]) / span
        if x <= 0.0:
            return p, 0.0, 0.0, 0.0
        if x >= 1.0:
            return p, 1.0, 0.0, 0.0
        # fm.min_jerk and its derivatives, on a float.
        return (p, x**3 * (10.0 - 15.0 * x + 6.0 * x * x), 30.0 * (x * (1.0 - x)) ** 2 / span,
                x * (60.0 - 180.0 * x + 120.0 * x * x) / (span * span))

    def _knots(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(has (n,), knots (P + 1, n, 3)); cached."""
        cached = getattr(self, "_cache", None)
        if cached is None or len(cached[0]) != n:
            has = np.zeros(n, dtype=bool)
            knots = np.zeros((len(self.knot_t_s), n, 3))
            for j, k in self.knots_B.items():
                has[j], knots[:, j] = True, k
            span = knots[:, has]
            self._half_width = float(np.abs(span[..., 1]).max()) if has.any() else 0.0
            self._reach = float(np.linalg.norm(span[..., :2], axis=-1).max()) if has.any() \
                else 0.0
            cached = (has, knots)
            self._cache = cached
            self._last = None
        return cached

    def at(self, t_s: float, n: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every member's offset, its rate and its acceleration at ``t_s``, vectorised.

        Returns:
            (has_slot (n,), offsets (n, 3) m, their rates (n, 3) m/s, their accelerations
            (n, 3) m/s^2), leader frame; rows without a slot are zero.
        """
        has, knots = self._knots(n)
        last = self._last
        if last is not None and last[0] == t_s:
            return last[2]
        phase = self._phase(t_s)
        if last is not None and last[1] == phase:  # e.g. no transition in progress
            self._last = (t_s, phase, last[2], last[3])
            return last[2]
        p, s, rate, acc = phase
        old, new = knots[p], knots[p + 1]
        step = new - old
        out = (has, (1.0 - s) * old + s * new, rate * step, acc * step)
        self._last = (t_s, phase, out, None)
        return out

    def at_stacked(self, t_s: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`at` as (has_slot (n,), (offsets, rates, accelerations) stacked (3, n, 3))."""
        out = self.at(t_s, n)
        last = self._last
        if last[3] is None:
            last = self._last = (*last[:3], np.stack(out[1:]))
        return out[0], last[3]

    def settled(self, n: int) -> tuple[bool, np.ndarray]:
        """(whether members 0 .. n - 1 all have a slot, :meth:`at_stacked` at any time from
        :attr:`t1_s` on: the same for all of them, the last phase blended to its end); cached."""
        cached = getattr(self, "_settled", None)
        if cached is None or cached[0] != n:
            has, stacked = self.at_stacked(self.t1_s, n)
            cached = self._settled = (n, bool(has.all()), stacked)
        return cached[1], cached[2]

    def half_width(self, n: int) -> float:
        """Largest lateral offset at any knot of the transition, m."""
        self._knots(n)
        return self._half_width

    def succession_distance(self, n: int) -> np.ndarray:
        """Each member's horizontal distance from slot 0 once the transition is over, rounded
        to the micrometre (inf without a slot), (n,) m: the succession rule's ranking."""
        cached = getattr(self, "_succession", None)
        if cached is None or len(cached) != n:
            cached = np.full(n, np.inf)
            for j in self.knots_B:
                if j < n:
                    cached[j] = round(float(np.linalg.norm(self.target_B(j)[:2])), 6)
            self._succession = cached
        return cached

    def reach(self, n: int) -> float:
        """Largest horizontal distance of an offset from the formation origin at any knot, m."""
        self._knots(n)
        return self._reach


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
        ref_a_W: Its acceleration, (3,) m/s^2, or None for zero.
        turn_accel_radps2: The frame's angular acceleration, rad/s^2.
    """

    t_s: float
    table: SlotTable
    heading_rad: float
    ref_p_W: np.ndarray
    ref_v_W: np.ndarray
    turn_rate_radps: float = 0.0
    ref_a_W: np.ndarray | None = None
    turn_accel_radps2: float = 0.0


class Broadcast(NamedTuple):
    """One member's radio payload besides its state."""

    lead: LeaderMsg | None  # present while the member leads
    hits: np.ndarray | None  # its latest ray hits, (k, 3), on the steps it scanned


def succession(believed: np.ndarray, alive: np.ndarray, active: np.ndarray,
               last_table) -> np.ndarray:
    """Who each member follows, from its own view only (the succession rule), (N,) ints.

    A member keeps its leader while it hears it. Once the leader is lost it follows the member
    whose slot in the last slot table it received lies nearest the leader's slot (ties to the
    lower index), so the new leader has the shortest way into slot 0; with no table, the
    lowest index it hears. The dense form: the guidance calls :func:`succession_from` with
    what its radio reports.

    Args:
        believed: Each member's leader so far, (N,).
        alive: Row i hears column j, (N, N) bool.
        active: Running members, (N,) bool.
        last_table: The last slot table each member followed (None if none), length N.
    """
    n = len(believed)
    lost = active & ~alive[np.arange(n), believed]
    return succession_from(believed, lost, lambda i: alive[i], last_table)


def succession_from(believed: np.ndarray, lost: np.ndarray,
                    alive_row: Callable[[int], np.ndarray], last_table) -> np.ndarray:
    """:func:`succession` given which members lost their leader and, for those, whom they hear.

    Args:
        believed: Each member's leader so far, (N,).
        lost: Running members that no longer hear their leader, (N,) bool.
        alive_row: Receiver i -> (N,) bool, whom it hears.
        last_table: The last slot table each member followed (None if none), length N.
    """
    n = len(believed)
    out = believed.copy()
    ids = np.arange(n)
    for i in np.flatnonzero(lost).tolist():
        L = int(out[i])
        table = last_table[i]
        candidates = alive_row(i) & (ids != L)
        if table is not None:
            dist = table.succession_distance(n)
            slotted = candidates & np.isfinite(dist)
            if slotted.any():
                d = np.where(slotted, dist, np.inf)
                out[i] = int(np.flatnonzero(d == d.min())[0])
                continue
        out[i] = int(np.argmax(candidates)) if candidates.any() else i
    return out
