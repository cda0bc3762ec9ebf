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
        joints = physics.bind([d.root_joint for d in drones])
        self.n = len(drones)
        self.qpos_idx = joints.qposadr[:, None] + np.arange(7)
        self.qvel_idx = joints.dofadr[:, None] + np.arange(6)
        self.body_ids = np.array([physics.bind(d.base).element_id for d in drones])
        self.rotor_site_ids = np.array(
            [physics.bind(d.rotor_sites).element_id for d in drones]
        ).reshape(self.n, ROTORS)
        self.thrust_ids = np.array(
            [physics.bind(d.thrust_actuators).element_id for d in drones]
        ).reshape(self.n, ROTORS)
        self.drag_ids = np.array(
            [physics.bind(d.drag_actuators).element_id for d in drones]
        ).reshape(self.n, ROTORS)
        self.geom_ids = [
            np.flatnonzero(physics.model.geom_bodyid == b) for b in self.body_ids
        ]

    def state(self, physics: mjcf.Physics) -> TeamState:
        """The team's current state (copies), read from qpos/qvel."""
        qpos, qvel = physics.data.qpos, physics.data.qvel
        pq = qpos[self.qpos_idx]
        vw = qvel[self.qvel_idx]
        return TeamState(p_W=pq[:, :3], q_WB=pq[:, 3:], v_W=vw[:, :3], w_B=vw[:, 3:])

    def set_state(self, physics: mjcf.Physics, state: TeamState) -> None:
        """Writes positions, orientations and velocities of all drones."""
        physics.data.qpos[self.qpos_idx] = np.concatenate([state.p_W, state.q_WB], axis=1)
        physics.data.qvel[self.qvel_idx] = np.concatenate([state.v_W, state.w_B], axis=1)

    def rotation(self, physics: mjcf.Physics) -> np.ndarray:
        """R_WB of each drone from the kinematics MuJoCo last computed, (N, 3, 3)."""
        return physics.data.xmat[self.body_ids].reshape(self.n, 3, 3)

    def rotor_height(self, physics: mjcf.Physics) -> np.ndarray:
        """World height of each rotor hub, (N, 4), m."""
        return physics.data.site_xpos[self.rotor_site_ids, 2]
