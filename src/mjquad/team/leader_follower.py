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

The radio is :class:`~mjquad.team.radio.Radio` (O(N) per step; the dense (N, N) reference
:class:`~mjquad.team.radio_dense.DenseRadio` gives the same references), and every per-step
cost is linear in N (N log N for the separation neighbours of a large team).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from mjquad.state import Event, Reference, TeamState
from mjquad.team import following, kernels, step_kernels
from mjquad.team import formation as fm
from mjquad.team.avoidance import AvoidanceConfig, Guide
from mjquad.team.comms import LinkConfig
from mjquad.team.fast_path import FastPathRole
from mjquad.team.leading import FALLBACK_SHAPE, LeaderRole  # noqa: F401 (FALLBACK_SHAPE: API)
from mjquad.team.mission import Mission
from mjquad.team.radio import Radio
from mjquad.team.reference import ReferenceSource
from mjquad.team.slots import Broadcast, LeaderMsg, Plan, SlotTable, succession_from

#: Peak acceleration of a slot, in a transition and as the formation frame turns, m/s^2. It
#: is fed forward, but the drones still lag an accelerating slot, the more the faster it
#: accelerates; at this value two neighbours' lags differ by < 0.3 m (see README).
SLOT_ACCEL_MPS2 = 0.25
#: Reynolds separation gain, 1/s of push per metre inside its reach. It acts through the
#: drones' tracking lag: 1.25 1/s (the old law) made a 3 m line oscillate apart; 0.3 was stable
#: with two neighbours inside, this leaves room for a grid's four.
SEPARATION_GAIN_PER_S = 0.15


class LeaderFollower(LeaderRole, FastPathRole, ReferenceSource):
    """Reference source for a team flying ``mission`` in formation.

    The mission's progress (and its obstacle rescue manoeuvres) is the :class:`Guide` that
    the leading member advances; sensed obstacle points reach it over the radio. ``radio``
    makes the radio of an episode from (n, link, control_dt_s, rng): :class:`Radio`, or the
    dense reference :class:`~mjquad.team.radio_dense.DenseRadio`.
    """

    def __init__(self, mission: Mission, plan: Plan, n: int, leader: int, link: LinkConfig,
                 control_dt_s: float, avoidance: AvoidanceConfig | None = None,
                 radio: Callable[..., Radio] = Radio, fast_path: bool = True) -> None:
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
        self.radio = radio
        self.fast_path = fast_path  # the common case's fast step (False: the general one only)
        self._ids = np.arange(n)
        self._others_cache: dict[int, np.ndarray] = {}
        self._mates: tuple | None = None
        self.k_pull = 1.0  # 1/s, the carrot's pull towards its aim
        # No two slots come closer than the guard distance (the loader's smallest spacing), and
        # the Reynolds separation acts only inside it: never against the formation itself.
        self.guard_m = min(plan.spacing_m, fm.min_spacing_m(
            plan.floor_m, link.latency_s + control_dt_s, mission.speed))
        self.r_sep = min(self.plan.separation_m, self.guard_m)
        self.k_sep = SEPARATION_GAIN_PER_S
        self.a_slot = SLOT_ACCEL_MPS2
        kernels.warm_up()  # numba's compile or cache load: here, not in the first step
        step_kernels.warm_up()

    # ------------------------------------------------------------------------------ set-up

    def reset(self, rng: np.random.Generator, state: TeamState) -> None:
        """Starts an episode from ``state`` (drones standing at their initial slots)."""
        self.link = self.radio(self.n, self.link_cfg, self.dt, rng)
        self._fast_reset(self.fast_path and isinstance(self.link, Radio)
                         and self.link.common_view and self.link.compiled)
        self.mission.reset()
        self.hits: dict[int, np.ndarray] = {}
        self._consumed: dict[tuple[int, int], float] = {}  # (leader, sender): stamp observed
        self._rows: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._members: tuple | None = None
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
        self._uniform: int | None = self.leader0  # the leader all believe in, if one
        # Per member, the last slot table it followed and the message it came in (objects).
        self.last_table = np.full(self.n, None, dtype=object)
        self.last_msg = np.full(self.n, None, dtype=object)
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
                        {i: Broadcast(m, None) for i, m in self.messages.items()})

    # ------------------------------------------------------------------------------ per step

    def __call__(self, t: float, state: TeamState, active: np.ndarray) -> Reference:
        p, v = state.p_W, state.v_W
        n, ids, link = self.n, self._ids, self.link
        leading = [self._uniform] if self._uniform is not None else \
            (self.believed_leader == ids).nonzero()[0].tolist()
        payloads = {i: Broadcast(self.messages.get(i), self.hits.get(i)) for i in leading}
        for i, h in self.hits.items():
            if i not in payloads:
                payloads[i] = Broadcast(None, h)
        sensed, self.hits = bool(self.hits), {}
        link.exchange(t, p, v, active, payloads)
        if (ref := self._fast_step(t, state, active, sensed)) is not None:
            return ref  # the common case (mjquad.team.fast_path), the same numbers
        self._rows = {}
        all_active = bool(active.all())
        first = 0 if all_active else int(active.argmax())  # the first running member
        if not active[first]:
            first = None
        leaders = self._leaders(active)
        self._note_leader_changes(t, leaders, first)
        self.believed_leader = leaders
        self._advance_mission(t, leaders, active, first)
        lead_ref = self.mission.leader(t)
        lead_p, lead_v = lead_ref.p_W[0], lead_ref.v_W[0]
        aim = self.carrot.copy()
        v_ff = np.zeros((n, 3))
        a_ff = np.zeros((n, 3))
        if self._uniform is not None:
            heads = [self._uniform] if active[self._uniform] else []
        else:
            heads = (active & (leaders == ids)).nonzero()[0].tolist()
        for i in heads:
            table = self._lead(t, i, *self._row(i, active), lead_p, lead_v)
            _, off, rate, acc = table.at(t, n)
            aim[i], v_ff[i] = lead_p, lead_v
            if table.at_stacked(t, n)[1][:, i].any():  # off the mission point
                o, vel, accel = fm.frame_motion(off[i][None], rate[i][None], acc[i][None],
                                                self.heading, self.turn_rate, self.turn_accel)
                aim[i] += o[0]
                v_ff[i] += vel[0]
                a_ff[i] = accel[0]
            self.messages[i] = LeaderMsg(t, table, self.heading, aim[i].copy(), v_ff[i].copy(),
                                         self.turn_rate, a_ff[i].copy(), self.turn_accel)
        if self._uniform is not None and all_active:
            fol = self._others(self._uniform)
        else:
            fol = (active & (leaders != ids)).nonzero()[0]
        if fol.size:
            following.follow(t, following.groups(fol, leaders, self.link, self._uniform),
                             self.link, self.v_last, self.last_table, self.last_msg,
                             lead_p[2], aim, v_ff, a_ff)
        self.v_last = v_ff  # not changed below
        ref_v = self._move_carrots(aim, v_ff, active)
        a_ff[:, 2] = 0.0
        if not all_active:
            a_ff[~active] = 0.0
        self._ideal_slots(t, state, active, all_active, lead_p[2])
        yaw = np.full(n, lead_ref.yaw_rad[0])
        return Reference(self.carrot.copy(), ref_v, a_ff, yaw)

    def _row(self, i: int, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Member i's view this step: (whom it hears (N,) bool, heard positions (N, 3) m)."""
        row = self._rows.get(i)
        if row is None:
            alive, p_W = self.link.row(i)
            if not active[i]:
                alive[:] = False
            row = self._rows[i] = (alive, p_W)
        return row

    def _others(self, leader: int) -> np.ndarray:
        """Every member but ``leader``, ascending (cached)."""
        cached = self._others_cache.get(leader)
        if cached is None:
            cached = self._others_cache[leader] = np.delete(self._ids, leader)
        return cached

    def sense(self, hits: list[np.ndarray]) -> None:
        """This step's ray hits of each member (broadcast with its next message)."""
        self.hits = {i: h for i, h in enumerate(hits) if len(h)}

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

    def _advance_mission(self, t: float, leaders: np.ndarray, active: np.ndarray,
                         first: int | None) -> None:
        """The leading member (of the first running member) feeds its map and advances the
        mission by one step."""
        if first is None:
            return
        L = int(leaders[first])
        link = self.link
        own = link.payload_of(L, L)
        if own is not None and own.hits is not None:
            self.mission.observe(own.hits)
        alive, heard_W = self._row(L, active)
        senders = [j for j in link.payload_senders() if j != L and alive[j]]
        if senders:
            stamps = link.stamps(np.full(len(senders), L), np.array(senders))
            for j, stamp in zip(senders, stamps.tolist(), strict=True):
                heard = link.payload_of(L, j)
                if heard is not None and heard.hits is not None \
                        and stamp > self._consumed.get((L, j), -np.inf):
                    self.mission.observe(heard.hits)
                    self._consumed[L, j] = stamp
        table = self.tables.get(L)
        half = 0.0 if table is None else table.half_width(self.n)
        self.mission.advance(t, self.dt, heard_W[alive], half)

    def telemetry(self) -> dict[str, np.ndarray]:
        """Per-step values for the log: ideal slots (truth) and the team's leader."""
        return {"slot_W": self.slot_W.copy(), "leader": np.array(self.team_leader)}

    # ------------------------------------------------------------------------------ helpers

    def _move_carrots(self, aim: np.ndarray, v_ff: np.ndarray, active: np.ndarray
                      ) -> np.ndarray:
        """Rate-limited references with Reynolds separation; returns their velocities."""
        if self.n > 1:  # the neighbours each member hears inside the reach
            v_sep = self.link.separation(active, self.r_sep, self.k_sep)
        else:
            v_sep = np.zeros((1, 3))
        # kernels.move_carrots_reference: pull, feed-forward and push, speed-limited.
        return kernels.move_carrots(v_ff, aim, self.carrot, v_sep, active, self.k_pull,
                                    self.plan.max_speed_mps, self.dt)

    def _leaders(self, active: np.ndarray) -> np.ndarray:
        """Who each member follows, from its own view only (:func:`succession_from`)."""
        believed = self.believed_leader
        if self._uniform is not None and self.link.heard_by_all(self._uniform):
            return believed  # everyone follows one leader, whom everyone hears
        lost = active & ~self.link.hears(self._ids, believed)
        if not lost.any():
            return believed
        # (A lost member is running, so its row is what its radio hears.)
        out = succession_from(believed, lost, self.link.alive_row, self.last_table)
        self._uniform = int(out[0]) if (out == out[0]).all() else None
        return out

    def _note_leader_changes(self, t: float, leaders: np.ndarray, first: int | None) -> None:
        if first is None:
            return
        team_leader = int(leaders[first])
        if team_leader != self.team_leader:
            self._events.append(Event(t, "leader_change", team_leader,
                                     f"drone {team_leader} takes the lead from drone "
                                     f"{self.team_leader}"))
            self.team_leader = team_leader

    def _ideal_slots(self, t: float, state: TeamState, active: np.ndarray, all_active: bool,
                     altitude_m: float) -> None:
        """Where each member should be given the true leader state (for metrics only)."""
        L = self.team_leader
        msg = self.messages.get(L)
        self.slot_W = state.p_W.copy()
        if msg is None:
            return
        has, off, _, _ = msg.table.at(t, self.n)
        cached = self._mates
        if all_active and cached is not None and cached[0] is msg.table and cached[1] == L:
            mates = cached[2]
        else:
            mates = (has & active & (self._ids != L)).nonzero()[0]
            self._mates = (msg.table, L, mates) if all_active else None
        if mates.size == 0:
            return
        self.slot_W[mates] = state.p_W[L] + fm.rotate(off[mates] - off[L], msg.heading_rad)
        self.slot_W[mates, 2] = altitude_m + off[mates, 2]
