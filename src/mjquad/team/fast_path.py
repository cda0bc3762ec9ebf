"""The guidance step's common case in a few calls: one leader, heard by all, everyone running,
no transition, reconfiguration or failure pending (most steps of most flights).

:class:`FastPathRole` checks that case in O(1) Python after the radio's (compiled) exchange, then
does what :meth:`LeaderFollower.__call__ <mjquad.team.leader_follower.LeaderFollower.__call__>`
would: the mission's progress (:meth:`~mjquad.team.avoidance.Guide.advance_on_path`), the
leader's heading and message, and the whole team's aims, separation, rate-limited references
and ideal slots in one compiled call (:func:`~mjquad.team.step_kernels.team_step`), with the
rotations of the slot offsets (numpy products) kept while the heading does not change. Anything
else returns None before any state is touched, and the general step runs; both give the same
numbers to the last bit (tests/test_comms.py flies teams both ways).
"""

from __future__ import annotations

import numpy as np

from mjquad.state import Reference, TeamState
from mjquad.team import formation as fm
from mjquad.team import kernels, step_kernels
from mjquad.team.radio import BRUTE_FORCE_MAX_N
from mjquad.team.slots import LeaderMsg, SlotTable

_ZERO3 = np.zeros(3)
_NO_ROWS = np.zeros((0, 3))


class FastPathRole:
    """Mixin of :class:`~mjquad.team.leader_follower.LeaderFollower`: its common-case step on
    a loss-free :class:`~mjquad.team.radio.Radio` (see the module docstring); ``self`` is the
    guidance."""

    def _fast_reset(self, enabled: bool) -> None:
        """Starts an episode: the fast step on (``enabled``) or off, its kept values cleared."""
        self._fast_on = enabled
        self.fast_steps = 0  # steps the fast path took this episode
        self._grid = self.n > BRUTE_FORCE_MAX_N  # neighbours from cells, else brute force
        self._fp_lead: tuple | None = None  # (table, leader, ok, reach, ideal offsets)
        self._fp_course: tuple | None = None  # (vx, vy, speed, course or None)
        self._fp_rel: tuple | None = None  # (stacked, leader, offsets from the leader's slot)
        self._fp_rot: tuple | None = None  # (those offsets, heading, rotated)
        self._fp_ideal: tuple | None = None  # (ideal offsets, heading, rotated)

    def _check_lead(self, table: SlotTable, leader: int) -> tuple:
        """Whether ``leader``'s own table fits the common case (it leads it with everyone in
        the general step's slot order, all slotted, the leader at the mission point)."""
        n = self.n
        full, stacked = table.settled(n)
        members = (leader, *[int(j) for j in self.order if j != leader])
        ok = table.leader == leader and full and table.members == members \
            and not stacked[:, leader].any()
        others = self._others(leader)
        off = stacked[0]
        return table, leader, ok, max(1.0, table.reach(n)), off[others] - off[leader]

    def _fast_step(self, t: float, state: TeamState, active: np.ndarray, sensed: bool
                   ) -> Reference | None:
        """The step after the radio's exchange at ``t``, or None (nothing changed) when it is
        not the common case; ``sensed``: ray hits went out with this step's messages."""
        n = self.n
        link, L = self.link, self._uniform
        if not self._fast_on:
            return None
        if L is None or not (link.all_sending and link.all_alive) or self.team_leader != L:
            return None
        table = self.tables.get(L)
        if table is None or t < table.t1_s:
            return None
        lead = self._fp_lead
        if lead is None or lead[0] is not table or lead[1] != L:
            lead = self._fp_lead = self._check_lead(table, L)
        if not lead[2]:
            return None
        inherited = self.last_table[L]
        if inherited is not None and inherited.t0_s > table.t0_s:
            return None
        if self.schedule and self.schedule[0][0] <= t + 1e-9:
            return None
        if link.payloads_pending(besides=L):  # hits the leader may hear: the general update
            sensed = True
        msg = None
        if n > 1:
            heard = link.payload_of(1 if L == 0 else 0, L)
            msg = None if heard is None else heard.lead
            if msg is None:
                return None
            full, stacked_d = msg.table.settled(n)
            if not full:
                return None
            if t < msg.table.t1_s:
                stacked_d = msg.table.at_stacked(t, n)[1]
        # ---- the common case: from here on as LeaderFollower.__call__
        guide = self.mission
        if sensed or not guide.advance_on_path(t, self.dt):
            self._rows = {}
            self._advance_mission(t, self.believed_leader, active, 0)
        lead_p, lead_v = guide.p_W, guide.v_W
        self._turn(lead_v, lead[3])
        heading = self.heading
        # (The guide never changes its _p and _v in place: the message may hold them.)
        self.messages[L] = LeaderMsg(t, table, heading, lead_p, lead_v, self.turn_rate, np.zeros(3),
                                   self.turn_accel)
        _, stacked_l = table.settled(n)
        if msg is None:
            rotated, ideal, w, alpha, ref_p, ref_v, ref_a, age, off_d = \
                _NO_ROWS, _NO_ROWS, 0.0, 0.0, lead_p, lead_v, _ZERO3, 0.0, stacked_l[0]
        else:
            self.last_table[:L] = msg.table
            self.last_table[L + 1:] = msg.table
            self.last_msg[:L] = msg
            self.last_msg[L + 1:] = msg
            age = t - msg.t_s
            rotated = self._followers(stacked_d, L,
                                      msg.heading_rad + msg.turn_rate_radps * age)
            ideal = self._ideal_rotated(lead[4], heading)
            w, alpha, ref_p, ref_v = msg.turn_rate_radps, msg.turn_accel_radps2, msg.ref_p_W, \
                msg.ref_v_W
            ref_a = _ZERO3 if msg.ref_a_W is None else msg.ref_a_W
            off_d = stacked_d[0]
        out, yaw = np.empty((5, n, 3)), np.empty(n)
        step_kernels.team_step(
            L, lead_p, lead_v, rotated, w, alpha, ref_p, ref_v, ref_a, age, lead_p[2], off_d,
            link.own_p_W, link.p_W, link.sender_alive(), self.r_sep, self.k_sep, self._grid,
            self.carrot, active, self.k_pull, self.plan.max_speed_mps, self.dt, state.p_W, ideal,
            stacked_l[0], self.route.yaw_rad, out, yaw)
        ref_p_W, ref_v_W, a_ff, self.v_last, self.slot_W = out
        self.fast_steps += 1
        return Reference(ref_p_W, ref_v_W, a_ff, yaw)

    def _turn(self, v: np.ndarray, reach: float) -> None:
        """The formation heading's step (``LeaderFollower._course`` and ``_lead``), with the
        course of the leader's velocity ``v`` kept while it does not change."""
        vx, vy = float(v[0]), float(v[1])
        c = self._fp_course
        if c is None or c[0] != vx or c[1] != vy:
            speed = float(np.hypot(v[0], v[1]))
            c = self._fp_course = (vx, vy, speed,
                                float(np.arctan2(v[1], v[0])) if speed >= 1e-6 else None)
        speed = c[2]
        if c[3] is not None:
            self.course = c[3]
        target = self.course
        before, rate_before = self.heading, self.turn_rate
        if before == target:  # what turn_toward gives: no step left to turn
            heading = before + 0.0
        else:
            spare = max(0.0, 0.8 * self.plan.max_speed_mps - speed)
            limit = min(self.plan.turn_rate_radps, spare / reach)
            heading = fm.turn_toward(before, target, rate_before, limit, self.a_slot / reach,
                                     self.dt)
        self.heading = heading
        self.turn_rate = (heading - before) / self.dt
        self.turn_accel = (self.turn_rate - rate_before) / self.dt

    def _followers(self, stacked: np.ndarray, leader: int, heading_rad: float) -> np.ndarray:
        """The followers' offsets, rates and accelerations from the leader's slot, rotated to
        the world (as ``following.follow``), (3 (N - 1), 3); kept while nothing changes."""
        r = self._fp_rel
        if r is None or r[0] is not stacked or r[1] != leader:
            ws = self._others(leader)
            r = self._fp_rel = (stacked, leader,
                             (stacked[:, ws] - stacked[:, leader, None]).reshape(-1, 3))
        rot = self._fp_rot
        if rot is None or rot[0] is not r[2] or rot[1] != heading_rad:
            rot = self._fp_rot = (r[2], heading_rad,
                                  kernels.rotate_stacked(r[2], heading_rad))
        return rot[2]

    def _ideal_rotated(self, rel_B: np.ndarray, heading_rad: float) -> np.ndarray:
        """The ideal slots' offsets from the leader rotated to the world (as
        ``LeaderFollower._ideal_slots``), (N - 1, 3); kept while the heading does not change."""
        c = self._fp_ideal
        if c is None or c[0] is not rel_B or c[1] != heading_rad:
            c = self._fp_ideal = (rel_B, heading_rad, fm.rotate(rel_B, heading_rad))
        return c[2]
