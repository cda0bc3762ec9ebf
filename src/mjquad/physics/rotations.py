"""Rotations: quaternions (w, x, y, z), rotation matrices and Z-Y-X Euler angles, (N, ...)."""

from __future__ import annotations

import numpy as np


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
