"""The flights a candidate is scored on: the seed's small steps and two mission-like flights.

Step tests (the seed's, from hover at 3 m): ``altitude`` +1 m, ``roll`` 0.1 rad, ``yaw`` 0.2
rad, ``x`` +2 m, each flown for the evaluator's ``duration_s`` (>= 4 s).

Mission tests (what the scenarios fly): take off from the floor, rotors at rest, as every
scenario starts, to the mission altitude by a step at t = 0, then leave at
:data:`DEPART_S` along a leg at the missions' 2 m/s with the velocity fed forward (the leader's
:class:`~mjquad.team.mission.Mission` reference itself), for :data:`MISSION_DURATION_S`; the
last seconds, from :data:`SETTLED_FROM_S`, show whether the flight has settled (a slowly
growing oscillation, which a 5 s leg hides, crashed the first gains tuned here 11 s into the
``free`` scenario's leg):

- ``takeoff_hold_5m``: 5 m, then hold it (``hover``, ``noise`` and ``wind``: the first
  14 s of the ``hover`` scenario, bit for bit); its "leg" is the hold, whose error is scored
  per :attr:`Case.track_scale_m` = 1 cm (the default PID holds to 1.5 cm RMS);
- ``takeoff_turn_10m``: 10 m (every formation scenario), then a leg along x and, 2 s later,
  a 90 degree turn (``free``; the ``obstacle``, ``reconfigure`` and ``failure`` legs are
  straight lines).
- ``takeoff_leg_5m`` (not in the ``mission`` loop): 5 m, then a straight leg.

Gust test (``gust``, the ``wind`` scenario's disturbance): hover at 3 m and hold it through
one vertical gust of the scenario's 10 m/s from 0.5 s to 2.5 s (:class:`OneGust`), flown for
the step tests' duration. Heading test (``heading``): the whole controller holds the hover
point through a 0.2 rad yaw step (the seed's ``yaw`` test flies the attitude loop alone).

The aerodynamics are the scenarios' defaults (ground effect, body drag, rotor inertia).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjquad.physics.wind import WindField
from mjquad.state import Reference, TeamState
from mjquad.team.mission import Mission
from mjquad.team.reference import ReferenceSource

#: Step tests start from hover at this height, m.
HOVER_Z_M = 3.0
#: Mission tests: the leg starts at this time, s, and the flight lasts MISSION_DURATION_S.
DEPART_S = 5.0
MISSION_DURATION_S = 14.0
#: Mission tests: from this time on, 6 s into the leg, a well-damped flight cruises calmly,
#: s (the cost's ``oscillation`` window).
SETTLED_FROM_S = 11.0
LEG_SPEED_MPS = 2.0
#: The gust test's gust: speed, m/s (the ``wind`` scenario's), and its window, s.
GUST_SPEED_MPS, GUST_WINDOW_S = 10.0, (0.5, 2.5)


@dataclass(frozen=True)
class Case:
    """One test flight.

    Attributes:
        name: Test name.
        quantity: Stepped variable: ``z``, ``x``, ``roll`` or ``yaw``.
        step: Step size, m or rad (for a mission test: the take-off altitude above the floor;
            for the gust test, none: 0).
        kind: ``"step"`` and ``"gust"`` start in the air (hover at :data:`HOVER_Z_M`, rotors
            at hover speed), ``"mission"`` on the floor (rotors at rest).
        waypoints_m: Leg after the take-off, (x, y) offsets from the start, m; () for none.
        attitude_only: The attitude loop alone flies the step (the seed's roll and yaw
            tests: U1 = m g / (cos phi cos theta), no position loop); else the whole
            controller tracks the reference (position, and yaw for a yaw step).
        track_scale_m: Error that scores 1 in a mission test's leg (or hold), m.
    """

    name: str
    quantity: str
    step: float
    kind: str = "step"
    waypoints_m: tuple[tuple[float, float], ...] = ()
    attitude_only: bool = False
    track_scale_m: float = 1.0

    @property
    def mission(self) -> bool:
        """A take-off and leg (a mission test)."""
        return self.kind == "mission"

    @property
    def world(self) -> tuple[str, bool]:
        """What the rollout world of this test must share with the others in it: the start
        (``"air"`` or ``"floor"``) and whether the gust blows."""
        return ("floor" if self.mission else "air", self.kind == "gust")

    def route(self) -> Mission:
        """The leader reference of a mission test, from (0, 0) at the floor."""
        return Mission(start_m=(0.0, 0.0), altitude_m=self.step, waypoints_m=self.waypoints_m,
                       speed_mps=LEG_SPEED_MPS, depart_s=DEPART_S)


TESTS = {
    "altitude": Case("altitude", "z", 1.0),
    "roll": Case("roll", "roll", 0.1, attitude_only=True),
    "yaw": Case("yaw", "yaw", 0.2, attitude_only=True),
    "x": Case("x", "x", 2.0),
    "takeoff_leg_5m": Case("takeoff_leg_5m", "z", 5.0, "mission", ((20.0, 0.0),)),
    "takeoff_hold_5m": Case("takeoff_hold_5m", "z", 5.0, "mission", track_scale_m=0.01),
    "takeoff_turn_10m": Case("takeoff_turn_10m", "z", 10.0, "mission",
                             ((4.0, 0.0), (4.0, 20.0))),
    "gust": Case("gust", "z", 0.0, "gust"),
    "heading": Case("heading", "yaw", 0.2),
}
LOOP_TESTS = {"altitude": ("altitude",), "attitude": ("roll", "yaw"), "position": ("x",),
              "all": ("altitude", "roll", "yaw", "x"),
              "mission": ("takeoff_hold_5m", "takeoff_turn_10m", "gust", "heading")}


class CaseReference(ReferenceSource):
    """References of one rollout world: fixed targets, and mission legs for some rows.

    Args:
        fixed: What each drone holds (its step target), rows (N, ...).
        legs: (rows, mission, origin_W) triples: those rows fly ``mission`` offset by
            ``origin_W`` (N, 3) (the drone's own start on the floor).

    The references of a time are computed once and kept (a world flies the same times in
    every generation): callers must not write into them.
    """

    def __init__(self, fixed: Reference,
                 legs: tuple[tuple[np.ndarray, Mission, np.ndarray], ...] = ()) -> None:
        self.fixed = fixed
        self.legs = legs
        self._at: dict[float, Reference] = {}

    def __call__(self, t_s: float, state: TeamState, active: np.ndarray) -> Reference:
        return self.at(t_s)

    def at(self, t_s: float) -> Reference:
        """The references at time ``t_s`` (they depend on nothing else)."""
        if not self.legs:
            return self.fixed
        ref = self._at.get(t_s)
        if ref is None:
            p, v = self.fixed.p_W.copy(), self.fixed.v_W.copy()
            for rows, mission, origin in self.legs:
                r = mission.leader(t_s)
                p[rows] = origin[rows] + r.p_W
                v[rows] = r.v_W
            ref = self._at[t_s] = Reference(p, v, self.fixed.a_W, self.fixed.yaw_rad)
        return ref


class OneGust(WindField):
    """Still air but for one gust of :data:`GUST_SPEED_MPS` straight up over
    :data:`GUST_WINDOW_S`."""

    def __call__(self, t_s: float, p_W: np.ndarray) -> np.ndarray:
        on = GUST_WINDOW_S[0] <= t_s < GUST_WINDOW_S[1]
        return np.broadcast_to(np.array([0.0, 0.0, GUST_SPEED_MPS if on else 0.0]), p_W.shape)

    def gust_windows(self, t_end_s: float) -> list[tuple[float, float, float]]:
        return [(*GUST_WINDOW_S, 1.0)] if GUST_WINDOW_S[0] < t_end_s else []
