"""Vectorised views of the team inside one MuJoCo world: state in, actuation out.

All arrays are ``(N, ...)`` over the team. Indices are resolved once, at construction, from the
compiled model, so reading the state of 100 drones is a handful of numpy gathers.
"""

from __future__ import annotations

import numpy as np
from dm_control import mjcf

from mjquad.physics.vehicle import ROTORS, Quadrotor
from mjquad.state import TeamState


class TeamView:
    """Index maps between the team's ``(N, ...)`` arrays and one compiled MuJoCo world."""

    def __init__(self, physics: mjcf.Physics, drones: list[Quadrotor]) -> None:
        n = self.n = len(drones)
        # One bind per kind of element for the whole team (a bind per drone costs more in
        # dm_control's per-call overhead than in the name look-ups themselves).
        joints = physics.bind([d.root_joint for d in drones])
        self.qpos_idx = joints.qposadr[:, None] + np.arange(7)
        self.qvel_idx = joints.dofadr[:, None] + np.arange(6)
        self.body_ids = np.array(physics.bind([d.base for d in drones]).element_id).reshape(n)
        self.rotor_site_ids = self._ids(physics, [d.rotor_sites for d in drones])
        self.thrust_ids = self._ids(physics, [d.thrust_actuators for d in drones])
        self.drag_ids = self._ids(physics, [d.drag_actuators for d in drones])
        self.geom_ids = _geoms_by_body(physics.model.geom_bodyid, self.body_ids)

    @staticmethod
    def _ids(physics: mjcf.Physics, per_drone: list[list]) -> np.ndarray:
        """Element ids of ROTORS elements per drone, (N, ROTORS)."""
        flat = [e for elements in per_drone for e in elements]
        return np.array(physics.bind(flat).element_id).reshape(len(per_drone), ROTORS)

    def state(self, physics: mjcf.Physics) -> TeamState:
        """The team's current state (copies), read from qpos/qvel."""
        return self.state_of(physics.data)

    def state_of(self, data) -> TeamState:
        """:meth:`state` from a data object with ``qpos`` and ``qvel`` (dm_control's wrapper or
        the raw ``mujoco.MjData``, which the control loop binds once: cheaper per call)."""
        pq = data.qpos[self.qpos_idx]
        vw = data.qvel[self.qvel_idx]
        return TeamState(p_W=pq[:, :3], q_WB=pq[:, 3:], v_W=vw[:, :3], w_B=vw[:, 3:])

    def set_state(self, physics: mjcf.Physics, state: TeamState) -> None:
        """Writes positions, orientations and velocities of all drones."""
        physics.data.qpos[self.qpos_idx] = np.concatenate([state.p_W, state.q_WB], axis=1)
        physics.data.qvel[self.qvel_idx] = np.concatenate([state.v_W, state.w_B], axis=1)

    def rotation(self, physics: mjcf.Physics) -> np.ndarray:
        """R_WB of each drone from the kinematics MuJoCo last computed, (N, 3, 3)."""
        return self.rotation_of(physics.data)

    def rotation_of(self, data) -> np.ndarray:
        """:meth:`rotation` from a data object with ``xmat`` (as :meth:`state_of`)."""
        return data.xmat[self.body_ids].reshape(self.n, 3, 3)

    def rotor_height(self, physics: mjcf.Physics) -> np.ndarray:
        """World height of each rotor hub, (N, 4), m."""
        return physics.data.site_xpos[self.rotor_site_ids, 2]


def _geoms_by_body(geom_bodyid: np.ndarray, body_ids: np.ndarray) -> list[np.ndarray]:
    """Ascending geom ids of each body in `body_ids` (``flatnonzero(geom_bodyid == b)`` for
    each b), in one pass over the geoms instead of one per body."""
    owner = np.full(int(max(geom_bodyid.max(initial=0), body_ids.max(initial=0))) + 1, -1)
    owner[body_ids] = np.arange(len(body_ids))
    drone_of_geom = owner[geom_bodyid]
    geoms = np.flatnonzero(drone_of_geom >= 0)
    order = geoms[np.argsort(drone_of_geom[geoms], kind="stable")]
    counts = np.bincount(drone_of_geom[geoms], minlength=len(body_ids))
    return np.split(order, np.cumsum(counts)[:-1])
