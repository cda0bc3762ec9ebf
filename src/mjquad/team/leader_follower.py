"""Decentralised leader–follower references with Reynolds' rules, reconfiguration and failures.

Each control step:
  1. every running member broadcasts its state over the :class:`~mjquad.team.comms.Link` (the
     leader's message also carries the slot table and the formation heading);
  2. each member decides who leads from what it heard: the first member alive in its view in
     the succession order (the scenario's leader, then the others by index);
  3. a member that leads flies the mission and, when its view of the team changes or a
     reconfiguration is due, re-assigns the slots (minimum total squared travel) with a
     synchronised minimum-jerk transition from the current offsets to the new ones;
  4. a follower aims at its slot around the leader's last broadcast state (extrapolated over
     the message age), adds Reynolds separation from the neighbours it hears, and moves its
     reference towards that aim at no more than ``max_speed_mps`` (velocity matching is the
     leader's velocity as feed-forward; cohesion is the pull towards the slot).
The true states are used only for the metrics (ideal slots), never for the decisions.
"""

from __future__ import annotations

import numpy as np

from mjquad.state import Event, Reference, TeamState
from mjquad.team import formation as fm
from mjquad.team.avoidance import AvoidanceConfig, Guide
from mjquad.team.comms import Link, LinkConfig
from mjquad.team.mission import Mission
from mjquad.team.reference import ReferenceSource
from mjquad.team.slots import Broadcast, LeaderMsg, Plan, SlotTable

FALLBACK_SHAPE = "wedge"


class LeaderFollower(ReferenceSource):
    """Reference source for a team flying ``mission`` in formation.

    The mission's progress (and its obstacle rescue manoeuvres) is the :class:`Guide` that
    the leading member advances; sensed obstacle points reach it over the radio.
    """

    def __init__(self, mission: Mission, plan: Plan, n: int, leader: int, link: LinkConfig,
                 control_dt_s: float, avoidance: AvoidanceConfig | None = None) -> None:
        self.route = mission
        self.mission = Guide(mission, avoidance or AvoidanceConfig())
        self.plan = plan
        self.n = n
        self.leader0 = leader
        self.link_cfg = link
        self.dt = control_dt_s
        self.order = np.array([leader] + [i for i in range(n) if i != leader])
        self.k_pull = 1.0  # 1/s, the carrot's pull towards its aim
        self.k_sep = 1.0   # fraction of max speed at full overlap

    # ------------------------------------------------------------------------------ set-up

    def reset(self, rng: np.random.Generator, state: TeamState) -> None:
        """Starts an episode from ``state`` (drones standing at their initial slots)."""
        self.link = Link(self.n, self.link_cfg, self.dt, rng)
        self.mission.reset()
        self.hits: list[np.ndarray | None] = [None] * self.n
        self._consumed = np.full((self.n, self.n), -np.inf)
        self.carrot = state.p_W.copy()
        self.carrot[:, 2] = self.route.points[0, 2]
        self._events: list[Event] = []
        self.schedule = list(self.plan.schedule)
        self.shape = self.plan.shape
        self.heading = self._course(0.0, None)
        self.turn_rate = 0.0
        self.tables: dict[int, SlotTable] = {}
        self.believed_leader = np.full(self.n, self.leader0)
        self.last_table: list[SlotTable | None] = [None] * self.n
        self.v_last = np.zeros((self.n, 3))
        self.team_leader = self.leader0
        self.slot_W = state.p_W.copy()
        members = tuple(int(i) for i in self.order)
        self.tables[self.leader0] = self._assign(0.0, self.leader0, members, state.p_W,
                                                 state.p_W[self.leader0], None, self.shape,
                                                 instant=True)
        self.messages: dict[int, LeaderMsg] = {}
        lead_ref = self.mission.leader(0.0)
        self.messages[self.leader0] = LeaderMsg(0.0, self.tables[self.leader0], self.heading,
                                                lead_ref.p_W[0], lead_ref.v_W[0])
        self.link.prime(0.0, state.p_W, state.v_W,
                        [Broadcast(self.messages.get(i), None) for i in range(self.n)])

    # ------------------------------------------------------------------------------ per step

    def __call__(self, t: float, state: TeamState, active: np.ndarray) -> Reference:
        p, v = state.p_W, state.v_W
        link = self.link
        leading = self.believed_leader == np.arange(self.n)
        payloads: list[Broadcast | None] = [None] * self.n
        for i in set(np.flatnonzero(leading).tolist()) | {
                k for k, h in enumerate(self.hits) if h is not None}:
            payloads[i] = Broadcast(self.messages.get(i) if leading[i] else None, self.hits[i])
        self.hits = [None] * self.n
        link.broadcast(t, p, v, active, payloads)
        link.deliver()
        link.hear_self(t, p, v, payloads)
        alive = link.alive(t) & active[:, None]
        leaders = self._leaders(alive, active)
        self._note_leader_changes(t, leaders, active)
        self.believed_leader = leaders
        self._advance_mission(t, leaders, alive, active)
        lead_ref = self.mission.leader(t)
        aim = self.carrot.copy()
        v_ff = np.zeros((self.n, 3))
        for i in np.flatnonzero(active & (leaders == np.arange(self.n))):
            L = int(leaders[i])
            if L == i:
                table = self._lead(t, i, alive[i], lead_ref.p_W[0], lead_ref.v_W[0])
                aim[i] = lead_ref.p_W[0] + fm.rotate(table.offset_B(i, t)[None],
                                                     self.heading)[0]
                v_ff[i] = lead_ref.v_W[0] + fm.rotate(table.offset_rate_B(i, t)[None],
                                                      self.heading)[0]
                self.messages[i] = LeaderMsg(t, table, self.heading, aim[i].copy(),
                                             v_ff[i].copy(), self.turn_rate)
                continue
        self._follow(t, leaders, active, aim, v_ff, lead_ref.p_W[0, 2])
        self.v_last = v_ff.copy()
        ref_v = self._move_carrots(aim, v_ff, alive, active)
        self._ideal_slots(t, state, active)
        yaw = np.full(self.n, lead_ref.yaw_rad[0])
        return Reference(self.carrot.copy(), ref_v, np.zeros((self.n, 3)), yaw)

    def _follow(self, t: float, leaders: np.ndarray, active: np.ndarray, aim: np.ndarray,
                v_ff: np.ndarray, altitude_m: float) -> None:
        """Followers' aims and feed-forward velocities, vectorised over those that share a
        leader and the same message from it (normally all of them)."""
        ids = np.arange(self.n)
        follower = active & (leaders != ids)
        if not follower.any():
            return
        stamps = self.link.stamp_s[ids, leaders]
        keys = {(int(leaders[i]), float(stamps[i])) for i in np.flatnonzero(follower)}
        for L, stamp in keys:
            group = np.flatnonzero(follower & (leaders == L) & (stamps == stamp))
            heard = self.link.payload_of(int(group[0]), L)
            msg = None if heard is None else heard.lead
            if msg is None:  # no slot from this leader yet: keep going as before
                v_ff[group] = self.v_last[group]
                continue
            has, old, new = msg.table.arrays(self.n)
            s, s_dot = msg.table.blend(t)
            with_slot = group[has[group]]
            v_ff[group[~has[group]]] = self.v_last[group[~has[group]]]
            if with_slot.size == 0:
                continue
            for i in with_slot:
                self.last_table[i] = msg.table
            off = (1.0 - s) * old[with_slot] + s * new[with_slot]
            off_L = (1.0 - s) * old[L] + s * new[L]
            rel_W = fm.rotate(off - off_L, msg.heading_rad)  # slot relative to the leader
            r_L = msg.ref_p_W + msg.ref_v_W * (t - msg.t_s)
            aim[with_slot] = r_L + rel_W
            aim[with_slot, 2] = altitude_m + off[:, 2]
            # Velocity matching: the leader's velocity, plus the slot's own motion (transition
            # blend and the turning of the formation frame).
            rel_rate = s_dot * ((new[with_slot] - old[with_slot]) - (new[L] - old[L]))
            spin = np.column_stack([-rel_W[:, 1], rel_W[:, 0], np.zeros(len(with_slot))])
            v_ff[with_slot] = (msg.ref_v_W + fm.rotate(rel_rate, msg.heading_rad)
                               + msg.turn_rate_radps * spin)

    def sense(self, hits: list[np.ndarray]) -> None:
        """This step's ray hits of each member (broadcast with its next message)."""
        self.hits = [h if len(h) else None for h in hits]

    @property
    def events(self) -> list[Event]:
        """Formation and mission events (reconfigurations, losses, rescues), in time order."""
        return sorted(self._events + self.mission.events, key=lambda e: e.t_s)

    @property
    def status(self) -> str:
        """``"blocked"`` once the mission cannot go on, else ``"ok"``."""
        return self.mission.status

    @property
    def message(self) -> str:
        """Why the mission is blocked (empty while it is not)."""
        return self.mission.message

    @property
    def detours(self) -> list[dict]:
        """The rescue manoeuvres the leading member planned (final plans)."""
        return list(self.mission.detours)

    def _advance_mission(self, t: float, leaders: np.ndarray, alive: np.ndarray,
                         active: np.ndarray) -> None:
        """The leading member feeds its map and advances the mission by one step."""
        running = np.flatnonzero(active)
        if running.size == 0:
            return
        L = int(leaders[running[0]])
        own = self.link.payload_of(L, L)
        if own is not None and own.hits is not None:
            self.mission.observe(own.hits)
        for j in np.flatnonzero(alive[L]):
            heard = self.link.payload_of(L, j)
            stamp = self.link.stamp_s[L, j]
            if j != L and heard is not None and heard.hits is not None \
                    and stamp > self._consumed[L, j]:
                self.mission.observe(heard.hits)
                self._consumed[L, j] = stamp
        table = self.tables.get(L)
        half = 0.0 if table is None else table.half_width(self.n)
        self.mission.advance(t, self.dt, self.link.p_W[L][alive[L]], half)

    def telemetry(self) -> dict[str, np.ndarray]:
        """Per-step values for the log: ideal slots (truth) and the team's leader."""
        return {"slot_W": self.slot_W.copy(), "leader": np.array(self.team_leader)}

    # ------------------------------------------------------------------------------ leader

    def _lead(self, t: float, me: int, heard: np.ndarray, mission_p: np.ndarray,
              mission_v: np.ndarray) -> SlotTable:
        """The leader's bookkeeping; returns its (possibly new) slot table."""
        me = int(me)
        members = (me, *(int(j) for j in self.order if heard[j] and j != me))
        old = self.tables.get(me)
        reshape = None
        while self.schedule and self.schedule[0][0] <= t + 1e-9:
            at, reshape = self.schedule.pop(0)
            self._events.append(Event(t, "reconfigure", None,
                                     f"reconfigure to '{reshape}' (scheduled at {at:g} s)"))
        before = self.heading
        self.heading = self._course(t, self.heading, mission_v, old)
        self.turn_rate = (self.heading - before) / self.dt
        if old is not None and reshape is None and old.members == members and old.leader == me:
            return old
        if reshape is not None:
            self.shape = reshape
        if old is not None and set(old.members) - set(members):
            lost = sorted(set(old.members) - set(members))
            self._events.append(Event(t, "member_lost", None,
                                     f"drone {me} (leading) no longer hears {lost}; "
                                     f"{len(members)} members reform"))
        positions = self.link.p_W[me]
        self.tables[me] = self._assign(t, me, members, positions, mission_p, old, self.shape)
        return self.tables[me]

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
        cur_B = {}
        for k, j in enumerate(members):
            prev = None if old is None or old.leader != me else old.offset_B(j, t)
            cur_B[j] = prev if prev is not None else rel_B[k]
        followers = list(members[1:])
        table = SlotTable(me, shape, members)
        table.new_B[me] = np.zeros(3)
        table.old_B[me] = cur_B[me]
        if followers:
            start = np.array([cur_B[j] for j in followers])
            idx = fm.assign(start, new_slots_B[1:])
            for j, k in zip(followers, idx, strict=True):
                table.new_B[j] = new_slots_B[1 + k]
                table.old_B[j] = cur_B[j]
        travel = max(float(np.linalg.norm(table.new_B[j] - table.old_B[j])) for j in members)
        # Minimum-jerk peak speed is 1.875 x the average: keep the slots' peak speed within
        # 80 % of what the speed limit leaves beside the leader's own speed.
        lead_speed = float(np.linalg.norm(self.mission.leader(t).v_W[0, :2]))
        peak = max(0.5, 0.8 * (self.plan.max_speed_mps - lead_speed))
        duration = 0.0 if instant else max(1.0, 1.875 * travel / peak)
        table.t0_s, table.t1_s = t, t + duration
        if not instant:
            self._events.append(Event(t, "slots", int(me),
                                     f"'{shape}' with {m} members, transition "
                                     f"{duration:.1f} s (until {t + duration:.1f} s)"))
        return table

    def _course(self, t: float, previous: float | None, v: np.ndarray | None = None,
                table: SlotTable | None = None) -> float:
        """Formation heading: the mission's course, turning no faster than the slots can follow.

        The turn rate is the smaller of ``turn_rate_radps`` and the rate at which the outermost
        slot, riding on the leader's speed, stays within 80 % of ``max_speed_mps``.
        """
        if v is None:
            v = self.mission.leader(t + self.dt).v_W[0]
        speed = float(np.hypot(v[0], v[1]))
        if speed < 1e-6:
            target = previous if previous is not None else self._first_course()
        else:
            target = float(np.arctan2(v[1], v[0]))
        if previous is None:
            return target
        reach = 1.0 if table is None else max(1.0, table.reach(self.n))
        spare = max(0.0, 0.8 * self.plan.max_speed_mps - speed)
        limit = min(self.plan.turn_rate_radps, spare / reach) * self.dt
        step = (target - previous + np.pi) % (2 * np.pi) - np.pi
        return previous + float(np.clip(step, -limit, limit))

    def _first_course(self) -> float:
        if len(self.route.seg_dir):
            d = self.route.seg_dir[0]
            return float(np.arctan2(d[1], d[0]))
        return self.route.yaw_rad

    # ------------------------------------------------------------------------------ helpers

    def _move_carrots(self, aim: np.ndarray, v_ff: np.ndarray, alive: np.ndarray,
                      active: np.ndarray) -> np.ndarray:
        """Rate-limited references with Reynolds separation; returns their velocities."""
        heard_p = self.link.p_W  # (N, N, 3): row i's view of everyone
        own = heard_p[np.arange(self.n), np.arange(self.n)]
        d_vec = own[:, None, :] - heard_p
        d2 = np.einsum("ijk,ijk->ij", d_vec, d_vec)
        r = self.plan.separation_m
        close = alive & (d2 < r * r) & (d2 > 1e-18)
        v_sep = np.zeros((self.n, 3))
        if close.any():
            i, j = np.nonzero(close)
            d = np.sqrt(d2[i, j])
            push = ((r - d) / (r * d))[:, None] * d_vec[i, j]
            np.add.at(v_sep, i, self.k_sep * self.plan.max_speed_mps * push)
            v_sep[:, 2] = 0.0
        v_cmd = v_ff + self.k_pull * (aim - self.carrot) + v_sep
        v_cmd[:, 2] = 0.0
        speed = np.linalg.norm(v_cmd[:, :2], axis=1)
        scale = np.minimum(1.0, self.plan.max_speed_mps / np.maximum(speed, 1e-12))
        v_cmd[:, :2] *= scale[:, None]
        v_cmd[~active] = 0.0
        self.carrot[:, :2] += v_cmd[:, :2] * self.dt
        self.carrot[:, 2] = aim[:, 2]
        return v_cmd

    def _leaders(self, alive: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Who each member follows, from its own view only (the succession rule).

        A member keeps its leader while it hears it. Once the leader is lost it follows the
        member whose slot in the last slot table it received lies nearest the leader's slot
        (ties to the lower index), so the new leader has the shortest way into slot 0 and the
        transitions stay short and non-crossing; with no table, the lowest index it hears.
        """
        out = self.believed_leader.copy()
        lost = active & ~alive[np.arange(self.n), out]
        for i in np.flatnonzero(lost):
            L = int(out[i])
            table = self.last_table[i]
            candidates = [j for j in range(self.n) if alive[i, j] and j != L]
            if table is not None:
                slotted = [j for j in candidates if j in table.new_B]
                if slotted:
                    candidates = slotted
                    dist = [round(float(np.linalg.norm(table.new_B[j][:2])), 6) for j in slotted]
                    out[i] = slotted[int(np.lexsort((slotted, dist))[0])]
                    continue
            out[i] = min(candidates) if candidates else i
        return out

    def _note_leader_changes(self, t: float, leaders: np.ndarray, active: np.ndarray) -> None:
        running = np.flatnonzero(active)
        if running.size == 0:
            return
        team_leader = int(leaders[running[0]])
        if team_leader != self.team_leader:
            self._events.append(Event(t, "leader_change", team_leader,
                                     f"drone {team_leader} takes the lead from drone "
                                     f"{self.team_leader}"))
            self.team_leader = team_leader

    def _ideal_slots(self, t: float, state: TeamState, active: np.ndarray) -> None:
        """Where each member should be given the true leader state (for metrics only)."""
        L = self.team_leader
        msg = self.messages.get(L)
        self.slot_W = state.p_W.copy()
        if msg is None:
            return
        has, old, new = msg.table.arrays(self.n)
        s, _ = msg.table.blend(t)
        off = (1.0 - s) * old + s * new
        mates = np.flatnonzero(has & active & (np.arange(self.n) != L))
        self.slot_W[mates] = state.p_W[L] + fm.rotate(off[mates] - off[L], msg.heading_rad)
        self.slot_W[mates, 2] = self.mission.leader(t).p_W[0, 2] + off[mates, 2]
