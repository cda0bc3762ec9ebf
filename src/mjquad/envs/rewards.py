"""Default rewards per task (hover, waypoint tracking, formation keeping), term by term.

Every term is per drone, computed from the *true* state after the step (the observation is the
noisy measurement; the reward is what actually happened), and a drone's reward is the sum of
its terms. Each term saturates, so one step's reward stays in [-1.1, 1] while the drone flies
(hover: [-0.2, 1], waypoint: [-0.3, 1]); the alive bonus pays for staying in the air and the
crash term costs 10 once.

=============  ======================================================  =====  ========  =========
term           value per drone                                          hover  waypoint  formation
=============  ======================================================  =====  ========  =========
``alive``      +w while the drone flies (0 on the step the run fails)   1      1         1
``position``   -w min(|p - p_ref| / 10 m, 1)                            1      1         0.5
``velocity``   -w min(|v - v_ref| / 5 m/s, 1)                           -      0.2       -
``attitude``   -w min(tilt / 1 rad, 1), tilt = angle of body z to up    0.1    0.1       0.1
``rate``       -w min(|w_B| / 10 rad/s, 1)                              0.1    -         -
``formation``  -w min(|p - slot| / 10 m, 1), followers (ideal slot)     -      -         0.5
``separation`` -w if closer than ``safety.min_separation_m`` to another  -      -         1
``crash``      -w on the step the run ends in a crash, collision,        10     10        10
               divergence, blocked mission or a state out of bounds
=============  ======================================================  =====  ========  =========

p_ref, v_ref are the team logic's references of the step (mission, slots, avoidance); the
ideal slot is the leader's true position plus the rotated slot offset (the metrics' formation
error). A drone whose motors were cut (``[[failures]]``) gets 0 in every term.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjquad.io.scenario import Scenario
from mjquad.state import Reference, TeamState

REWARDS = ("hover", "waypoint", "formation")

#: Term weights per task (see the module table).
WEIGHTS: dict[str, dict[str, float]] = {
    "hover": {"alive": 1.0, "position": 1.0, "attitude": 0.1, "rate": 0.1, "crash": 10.0},
    "waypoint": {"alive": 1.0, "position": 1.0, "velocity": 0.2, "attitude": 0.1,
                 "crash": 10.0},
    "formation": {"alive": 1.0, "position": 0.5, "attitude": 0.1, "formation": 0.5,
                  "separation": 1.0, "crash": 10.0},
}
#: Saturation scales: a term reaches its full weight at this error.
SCALES = {"position": 10.0, "velocity": 5.0, "attitude": 1.0, "rate": 10.0, "formation": 10.0}


@dataclass(frozen=True)
class RewardInput:
    """What the reward sees after one step.

    Attributes:
        state: True team state.
        ref: References of the step.
        slot_W: Ideal slot positions, (N, 3) m.
        leader: Index of the team's leader.
        active: Drones still flying, (N,) bool.
        failed: The run ended badly on this step (crash, collision, divergence, blocked,
            out of bounds).
        min_separation_m: The scenario's ``safety.min_separation_m``.
    """

    state: TeamState
    ref: Reference
    slot_W: np.ndarray
    leader: int
    active: np.ndarray
    failed: bool
    min_separation_m: float


def default_task(sc: Scenario) -> str:
    """``hover`` for one drone without waypoints, ``waypoint`` for one drone with them,
    ``formation`` for a team."""
    if sc.team.size > 1:
        return "formation"
    return "waypoint" if sc.mission.waypoints_m else "hover"


class Reward:
    """One task's default reward.

    Args:
        task: One of :data:`REWARDS`.

    Raises:
        ValueError: for an unknown task.
    """

    def __init__(self, task: str) -> None:
        if task not in REWARDS:
            raise ValueError(f"reward = {task!r}: must be one of {', '.join(REWARDS)}")
        self.task = task
        self.weights = dict(WEIGHTS[task])

    def terms(self, inp: RewardInput) -> dict[str, np.ndarray]:
        """Each term per drone, (N,) each; their sum is each drone's reward."""
        s = inp.state
        flying = inp.active & ~inp.failed
        out: dict[str, np.ndarray] = {}
        for name, weight in self.weights.items():
            if name == "alive":
                out[name] = np.where(flying, weight, 0.0)
                continue
            if name == "crash":
                out[name] = np.where(inp.active & inp.failed, -weight, 0.0)
                continue
            if name == "separation":
                v = -weight * close_to_another(s.p_W, inp.active, inp.min_separation_m)
            else:
                # fmin: a non-finite error (a diverged state) counts as saturated
                v = -weight * np.fmin(_error(name, inp) / SCALES[name], 1.0)
                if name == "formation":
                    v[inp.leader] = 0.0
            out[name] = np.where(flying, v, 0.0)
        return out


def _error(name: str, inp: RewardInput) -> np.ndarray:
    """The error a saturating term measures, per drone, (N,)."""
    s = inp.state
    if name == "position":
        d = s.p_W - inp.ref.p_W
    elif name == "velocity":
        d = s.v_W - inp.ref.v_W
    elif name == "formation":
        d = s.p_W - inp.slot_W
    elif name == "rate":
        d = s.w_B
    else:  # attitude: the tilt of body z from world up, cos = 1 - 2 (qx^2 + qy^2)
        q = s.q_WB
        cos_tilt = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2) / np.einsum("ni,ni->n", q, q)
        return np.arccos(np.clip(cos_tilt, -1.0, 1.0))
    return np.sqrt(np.einsum("ni,ni->n", d, d))


def close_to_another(p_W: np.ndarray, active: np.ndarray, limit_m: float) -> np.ndarray:
    """1.0 for each active drone whose centre is within ``limit_m`` of another active one."""
    n = p_W.shape[0]
    if n < 2:
        return np.zeros(n)
    d = np.linalg.norm(p_W[:, None, :] - p_W[None, :, :], axis=2)
    d[~active, :] = np.inf
    d[:, ~active] = np.inf
    np.fill_diagonal(d, np.inf)
    return (np.min(d, axis=1) < limit_m).astype(float)
