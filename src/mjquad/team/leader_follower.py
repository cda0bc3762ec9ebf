"""Decentralised leader–follower references with Reynolds' rules, reconfiguration and failures.

Each guidance step:
  1. every running member broadcasts its state over the :class:`~mjquad.team.comms.Link`; the
     leader's message also carries the slot table, the formation heading, its turn rate and
     angular acceleration, and its own reference (position, velocity, acceleration);
  2. each member decides who leads from what it heard (the succession rule, :meth:`_leaders`);
  3. a member that leads flies the mission and, when its view of the team changes or a
     reconfiguration is due, plans a transition (:func:`~mjquad.team.formation.plan_transition`)
     that keeps every two slots at least the guard distance apart (the smallest spacing the
     scenario loader accepts), but not while a transition is in progress: a new plan starts
     at rest, so it waits for that one to end; a member that takes the lead carries on with
     the table the team is flying;
  4. a follower aims at its slot around the leader's last broadcast reference (extrapolated
     over the message age), with the slot's velocity and acceleration (its transition and the
     turning of the formation frame) as feed-forward, adds Reynolds separation from the
     neighbours it hears inside the guard distance, and moves its reference towards the aim
     at no more than ``max_speed_mps``.
Slots accelerate at no more than :data:`SLOT_ACCEL_MPS2`, in transitions and as the frame
turns, so the drones track them to within the tracking allowance of
:func:`~mjquad.team.formation.min_spacing_m`. The true states are used only for the metrics
(ideal slots), never for the decisions.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjquad.state import Event, Reference, TeamState
from mjquad.team import formation as fm
from mjquad.team.avoidance import AvoidanceConfig, Guide
from mjquad.team.comms import Link, LinkConfig
from mjquad.team.mission import Mission
from mjquad.team.reference import ReferenceSource
from mjquad.team.slots import Broadcast, LeaderMsg, Plan, SlotTable, succession

FALLBACK_SHAPE = "wedge"
#: Peak acceleration of a slot, in a transition and as the formation frame turns, m/s^2. It
#: is fed forward, but the drones still lag an accelerating slot, the more the faster it
#: accelerates; at this value two neighbours' lags differ by < 0.3 m (see README).
SLOT_ACCEL_MPS2 = 0.25
#: Reynolds separation gain, 1/s of push per metre inside its reach. It acts through the
#: drones' tracking lag: 1.25 1/s (the old law) made a 3 m line oscillate apart; 0.3 was stable
#: with two neighbours inside, this leaves room for a grid's four.
SEPARATION_GAIN_PER_S = 0.15


class LeaderFollower(ReferenceSource):
    """Reference source for a team flying ``mission`` in formation.

    The mission's progress (and its obstacle rescue manoeuvres) is the :class:`Guide` that
    the leading member advances; sensed obstacle points reach it over the radio.
    """

    def __init__(self, mission: Mission, plan: Plan, n: int, leader: int, link: LinkConfig,
                 control_dt_s: float, avoidance: AvoidanceConfig | None = None) -> None:
        self.route = mission
        self.mission = Guide(mission, avoidance or AvoidanceConfig())
        if avoidance is not None:
            plan = dataclasses.replace(plan, hull_radius_m=avoidance.hull_radius_m)
        self.plan = plan
        self.n = n
        self.leader0 = leader
        self.link_cfg = link
        self.dt = control_dt_s
        self.order = np.array([leader] + [i for i in range(n) if i != leader])
        self.k_pull = 1.0  # 1/s, the carrot's pull towards its aim
        # No two slots come closer than the guard distance (the loader's smallest spacing), and
        # the Reynolds separation acts only inside it: never against the formation itself.
        self.guard_m = min(plan.spacing_m, fm.min_spacing_m(
            plan.floor_m, link.latency_s + control_dt_s, mission.speed))
        self.r_sep = min(self.plan.separation_m, self.guard_m)
        self.k_sep = SEPARATION_GAIN_PER_S
        self.a_slot = SLOT_ACCEL_MPS2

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
        self.course = self._first_course()
        self.heading = self._course(0.0, None)
        self.turn_rate = self.turn_accel = 0.0
        self.lost_noted: set[int] = set()
        self.tables: dict[int, SlotTable] = {}
        self.believed_leader = np.full(self.n, self.leader0)
        self.last_table: list[SlotTable | None] = [None] * self.n
        self.last_msg: list[LeaderMsg | None] = [None] * self.n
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
        a_ff = np.zeros((self.n, 3))
        for i in np.flatnonzero(active & (leaders == np.arange(self.n))):
            table = self._lead(t, int(i), alive[i], lead_ref.p_W[0], lead_ref.v_W[0])
            _, off, rate, acc = table.at(t, self.n)
            aim[i], v_ff[i] = lead_ref.p_W[0], lead_ref.v_W[0]
            if off[i].any() or rate[i].any() or acc[i].any():  # off the mission point
                o, vel, accel = fm.frame_motion(off[i][None], rate[i][None], acc[i][None],
                                                self.heading, self.turn_rate, self.turn_accel)
                aim[i] += o[0]
                v_ff[i] += vel[0]
                a_ff[i] = accel[0]
            self.messages[i] = LeaderMsg(t, table, self.heading, aim[i].copy(), v_ff[i].copy(),
                                         self.turn_rate, a_ff[i].copy(), self.turn_accel)
        self._follow(t, leaders, active, aim, v_ff, a_ff, lead_ref.p_W[0, 2])
        self.v_last = v_ff.copy()
        ref_v = self._move_carrots(aim, v_ff, alive, active)
        a_ff[:, 2] = 0.0
        a_ff[~active] = 0.0
        self._ideal_slots(t, state, active)
        yaw = np.full(self.n, lead_ref.yaw_rad[0])
        return Reference(self.carrot.copy(), ref_v, a_ff, yaw)

    def _follow(self, t: float, leaders: np.ndarray, active: np.ndarray, aim: np.ndarray,
                v_ff: np.ndarray, a_ff: np.ndarray, altitude_m: float) -> None:
        """Followers' aims and feed-forward velocities and accelerations, vectorised over
        those that share a leader and the same message from it (normally all of them)."""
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
            has, off, rate, acc = msg.table.at(t, self.n)
            with_slot = group[has[group]]
            v_ff[group[~has[group]]] = self.v_last[group[~has[group]]]
            if with_slot.size == 0:
                continue
            for i in with_slot:
                self.last_table[i], self.last_msg[i] = msg.table, msg
            # The slot relative to the leader's, and how it moves: the transition blend and
            # the turning of the formation frame (extrapolated over the message's age).
            age = t - msg.t_s
            rel_W, vel_W, acc_W = fm.frame_motion(
                off[with_slot] - off[L], rate[with_slot] - rate[L], acc[with_slot] - acc[L],
                msg.heading_rad + msg.turn_rate_radps * age, msg.turn_rate_radps,
                msg.turn_accel_radps2)
            r_L = msg.ref_p_W + msg.ref_v_W * age
            aim[with_slot] = r_L + rel_W
            aim[with_slot, 2] = altitude_m + off[with_slot, 2]
            # Velocity matching: the leader's velocity, plus the slot's own motion.
            v_ff[with_slot] = msg.ref_v_W + vel_W
            a_ff[with_slot] = acc_W if msg.ref_a_W is None else msg.ref_a_W + acc_W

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

    # ------------------------------------------------------------------------------ helpers

    def _move_carrots(self, aim: np.ndarray, v_ff: np.ndarray, alive: np.ndarray,
                      active: np.ndarray) -> np.ndarray:
        """Rate-limited references with Reynolds separation; returns their velocities."""
        v_sep = fm.separation_push(self.link.p_W, alive, self.r_sep, self.k_sep)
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
        """Who each member follows, from its own view only (:func:`succession`)."""
        return succession(self.believed_leader, alive, active, self.last_table)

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
        has, off, _, _ = msg.table.at(t, self.n)
        mates = np.flatnonzero(has & active & (np.arange(self.n) != L))
        self.slot_W[mates] = state.p_W[L] + fm.rotate(off[mates] - off[L], msg.heading_rad)
        self.slot_W[mates, 2] = self.mission.leader(t).p_W[0, 2] + off[mates, 2]
