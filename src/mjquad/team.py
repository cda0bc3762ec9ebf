"""Vectorised views of the team inside one MuJoCo world: state in, actuation out.

All arrays are ``(N, ...)`` over the team. Indices are resolved once, at construction, from the
compiled model, so reading the state of 100 drones is a handful of numpy gathers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dm_control import mjcf

from mjquad.vehicle import ROTORS, Quadrotor


@dataclass(frozen=True)
class TeamState:
    """True kinematic state of the team.

    Attributes:
        p_W: Positions (body origin = CoM), world frame, shape (N, 3), m.
        q_WB: Body-to-world quaternions (w, x, y, z), shape (N, 4).
        v_W: Linear velocities, world frame, shape (N, 3), m/s.
        w_B: Angular velocities, body frame, shape (N, 3), rad/s.
    """

    p_W: np.ndarray
    q_WB: np.ndarray
    v_W: np.ndarray
    w_B: np.ndarray


def quat_to_rotmat(q_WB: np.ndarray) -> np.ndarray:
    """Rotation matrices R_WB from (w, x, y, z) quaternions, shape (N, 4) -> (N, 3, 3)."""
    q = q_WB / np.linalg.norm(q_WB, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def euler_zyx(q_WB: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (Z-Y-X Tait-Bryan, as in Bouabdallah) of (N, 4) quaternions, (N, 3) rad."""
    w, x, y, z = q_WB.T
    out = np.empty((q_WB.shape[0], 3))
    out[:, 0] = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    out[:, 1] = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    out[:, 2] = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return out


def euler_rates(rpy: np.ndarray, w_B: np.ndarray) -> np.ndarray:
    """Euler angle rates (phi_dot, theta_dot, psi_dot) from body rates, (N, 3) -> (N, 3) rad/s."""
    phi, theta = rpy[:, 0], rpy[:, 1]
    p, q, r = w_B.T
    sphi, cphi = np.sin(phi), np.cos(phi)
    ctheta = np.maximum(np.cos(theta), 1e-6)
    a = q * sphi + r * cphi
    out = np.empty_like(w_B)
    out[:, 0] = p + a * np.tan(theta)
    out[:, 1] = q * cphi - r * sphi
    out[:, 2] = a / ctheta
    return out


def quat_from_euler_zyx(rpy: np.ndarray) -> np.ndarray:
    """(w, x, y, z) quaternions from roll, pitch, yaw, (N, 3) -> (N, 4)."""
    hr, hp, hy = 0.5 * np.moveaxis(np.asarray(rpy, float), -1, 0)
    cr, sr, cp, sp, cy, sy = np.cos(hr), np.sin(hr), np.cos(hp), np.sin(hp), np.cos(hy), np.sin(hy)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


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
