"""The leading member's bookkeeping of :class:`~mjquad.team.leader_follower.LeaderFollower`
(step 3 of its module docstring): who is in its team, when to re-plan the slots, the
transitions' slot tables and the formation heading."""

from __future__ import annotations

import numpy as np

from mjquad.state import Event
from mjquad.team import formation as fm
from mjquad.team.slots import SlotTable

FALLBACK_SHAPE = "wedge"


class LeaderRole:
    """Mixin of :class:`~mjquad.team.leader_follower.LeaderFollower`: the methods of a member
    that leads (they read and update the guidance's state, ``self``)."""

    def _lead(self, t: float, me: int, heard: np.ndarray, heard_W: np.ndarray,
              mission_p: np.ndarray, mission_v: np.ndarray) -> SlotTable:
        """The leader's bookkeeping; returns its (possibly new) slot table."""
        me = int(me)
        members = self._members_heard(me, heard)
        old = self.tables.get(me)
        inherited = self.last_table[me]
        if inherited is not None and (old is None or inherited.t0_s > old.t0_s):
            # Taking the lead: carry on with the table the team is flying, and turn the frame
            # on from where the followers have been extrapolating it.
            old = self.tables[me] = inherited
            msg = self.last_msg[me]
            self.heading = msg.heading_rad + msg.turn_rate_radps * (t - self.dt - msg.t_s)
            self.turn_rate = msg.turn_rate_radps
        # A transition in progress is flown to its end before anything else changes: a new
        # plan starts at rest, so re-planning while the slots move would step their velocity.
        moving = old is not None and t < old.t1_s - 1e-9
        reshape = None
        while not moving and self.schedule and self.schedule[0][0] <= t + 1e-9:
            at, reshape = self.schedule.pop(0)
            self._events.append(Event(t, "reconfigure", None,
                                     f"reconfigure to '{reshape}' (scheduled at {at:g} s)"))
        before, rate_before = self.heading, self.turn_rate
        self.heading = self._course(t, self.heading, mission_v, old)
        self.turn_rate = (self.heading - before) / self.dt
        self.turn_accel = (self.turn_rate - rate_before) / self.dt
        lost = sorted(set(old.members) - set(members) - self.lost_noted) \
            if old is not None and old.members != members else []
        if lost:
            self.lost_noted.update(lost)
            after = f" once the transition ends at {old.t1_s:.1f} s" if moving else ""
            self._events.append(Event(t, "member_lost", None,
                                     f"drone {me} (leading) no longer hears {lost}; "
                                     f"{len(members)} members reform{after}"))
        if moving or (old is not None and reshape is None and old.members == members
                      and old.leader == me):
            return old
        if reshape is not None:
            self.shape = reshape
        self.tables[me] = self._assign(t, me, members, heard_W, mission_p, old, self.shape)
        return self.tables[me]

    def _members_heard(self, me: int, heard: np.ndarray) -> tuple[int, ...]:
        """``me`` and the members it hears, in slot order (the same tuple while unchanged)."""
        cached = self._members
        if cached is not None and cached[0] == me and np.array_equal(cached[1], heard):
            return cached[2]
        seen = self.order[heard[self.order]]
        members = (me, *seen[seen != me].tolist())
        self._members = (me, heard.copy(), members)
        return members

    def _assign(self, t: float, me: int, members: tuple[int, ...], positions: np.ndarray,
                mission_p: np.ndarray, old: SlotTable | None, shape: str,
                instant: bool = False) -> SlotTable:
        """Slots around the mission point for ``members`` (``me`` leading, slot 0).

        Offsets are relative to the mission's reference point, so a member that takes the lead
        away from the path blends into slot 0 like every other member into its slot: all
        transitions are straight lines in the formation frame, synchronised (same start and
        end), which is what makes the squared-travel assignment collision-free.
        """
        members = (int(me), *[int(j) for j in members if j != me])
        m = len(members)
        if not fm.admits(shape, m) or (shape == "custom" and m != self.n):
            self._events.append(Event(t, "formation_fallback", None,
                                     f"'{shape}' cannot hold {m} drones; flying "
                                     f"'{FALLBACK_SHAPE}'"))
            shape = FALLBACK_SHAPE
        custom = self.plan.custom_m if shape == "custom" else None
        new_slots_B = fm.slots(shape, m, self.plan.spacing_m, custom)
        heading = self.heading
        rel_B = fm.rotate(positions[list(members)] - mission_p, -heading)
        rel_B[:, 2] = 0.0  # altitude is held by the mission, not blended
        # Start from where the members aim, not where they are: the table in force (its own
        # or the last one it followed; offsets are about the mission point), so no aim jumps.
        known = old if old is not None and old.leader == me else self.last_table[me]
        start = rel_B.copy()
        for k, j in enumerate(members):
            prev = None if known is None else known.offset_B(j, t)
            if prev is not None:
                start[k] = prev
        plan = fm.plan_transition(start, new_slots_B, self.guard_m)
        # Keep the slots' peak speed within 80 % of what the speed limit leaves beside the
        # leader's own speed (the cruise speed at least: the leader may depart while the slots
        # are still moving), and their peak acceleration within a_slot.
        lead_speed = max(float(np.linalg.norm(self.mission.leader(t).v_W[0, :2])),
                         self.route.speed if self.route.length_m > 0 else 0.0)
        peak = max(0.5, 0.8 * (self.plan.max_speed_mps - lead_speed))
        spans = [0.0] * (len(plan.knots_B) - 1) if instant else \
            fm.phase_spans_s(plan.knots_B, peak, self.a_slot)
        table = SlotTable.from_plan(me, shape, members, plan, t, spans)
        if not instant:
            self._events.append(Event(t, "slots", int(me), table.describe(plan)))
        return table

    def _course(self, t: float, previous: float | None, v: np.ndarray | None = None,
                table: SlotTable | None = None) -> float:
        """Formation heading: the mission's course, turning no faster than the slots can follow.

        The turn rate is the smaller of ``turn_rate_radps`` and the rate at which the outermost
        slot, riding on the leader's speed, stays within 80 % of ``max_speed_mps``; it ramps up
        and down (:func:`~mjquad.team.formation.turn_toward`).
        """
        if v is None:
            v = self.mission.leader(t + self.dt).v_W[0]
        speed = float(np.hypot(v[0], v[1]))
        if speed >= 1e-6:  # standing, the frame finishes its turn to the last course
            self.course = float(np.arctan2(v[1], v[0]))
        target = self.course
        if previous is None:
            return target
        reach = 1.0 if table is None else max(1.0, table.reach(self.n))
        spare = max(0.0, 0.8 * self.plan.max_speed_mps - speed)
        limit = min(self.plan.turn_rate_radps, spare / reach)  # outermost slot within a_slot:
        return fm.turn_toward(previous, target, self.turn_rate, limit, self.a_slot / reach,
                              self.dt)

    def _first_course(self) -> float:
        if len(self.route.seg_dir):
            d = self.route.seg_dir[0]
            return float(np.arctan2(d[1], d[0]))
        return self.route.yaw_rad
