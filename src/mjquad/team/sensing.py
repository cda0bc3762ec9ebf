"""Obstacle sensing: a horizontal fan of MuJoCo ray casts from each drone (a scanning rangefinder).

Rays see only the obstacle geoms (geom group :data:`OBSTACLE_GROUP`), not the floor or the other
drones, and stop at ``range_m``. The avoidance logic receives the hit points, never the obstacle
list.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjquad.physics.arena import OBSTACLE_GROUP


class ObstacleSensor:
    """Role: the obstacle sensor of each drone. The default senses nothing."""

    def reset(self) -> None:
        """Starts an episode (the scan schedule from its first step)."""

    def due(self) -> bool:
        """Whether this control step scans."""
        return False

    def scan(self, physics, p_W: np.ndarray, body_ids: np.ndarray,
             active: np.ndarray) -> list[np.ndarray]:
        """Hit points of each drone's sensor, a list of (k_i, 3) arrays, m."""
        return [np.zeros((0, 3)) for _ in range(len(p_W))]


class NoObstacleSensor(ObstacleSensor):
    """No obstacle sensor."""


class RayFan(ObstacleSensor):
    """``n_rays`` horizontal rays, evenly spaced over 360 degrees, from each drone's CoM.

    Args:
        n_rays: Rays per scan (angular resolution 360 / n_rays degrees).
        range_m: Maximum range, m.
        every: Scan every this many control steps (the rangefinder's rate).
    """

    def __init__(self, *, n_rays: int = 120, range_m: float = 30.0, every: int = 5) -> None:
        if n_rays < 8:
            raise ValueError(f"ray fan needs >= 8 rays, got {n_rays}")
        if not range_m > 0:
            raise ValueError(f"ray range_m must be > 0, got {range_m!r}")
        self.n_rays = n_rays
        self.range_m = float(range_m)
        self.every = max(1, int(every))
        ang = np.linspace(0.0, 2.0 * np.pi, n_rays, endpoint=False)
        self.dirs = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(n_rays)])
        self._vec = self.dirs.ravel().copy()
        self._group = np.zeros(6, dtype=np.uint8)
        self._group[OBSTACLE_GROUP] = 1
        self._geomid = np.zeros(n_rays, dtype=np.int32)
        self._dist = np.zeros(n_rays)
        self._calls = 0

    def reset(self) -> None:
        """Scans at the first control step, then every ``every`` steps."""
        self._calls = 0

    def due(self) -> bool:
        """Whether this control step scans (advances the internal counter)."""
        self._calls += 1
        return (self._calls - 1) % self.every == 0

    def scan(self, physics, p_W: np.ndarray, body_ids: np.ndarray,
             active: np.ndarray) -> list[np.ndarray]:
        """Hit points of each drone's fan, a list of (k_i, 3) arrays (empty when nothing is hit).

        Args:
            physics: The compiled world (kinematics current).
            p_W: Drone positions, (N, 3) m.
            body_ids: Each drone's body, excluded from its own rays, (N,).
            active: Drones whose sensor works (failed drones sense nothing), (N,).
        """
        model, data = physics.model.ptr, physics.data.ptr
        out = []
        for i, p in enumerate(p_W):
            if not active[i]:
                out.append(np.zeros((0, 3)))
                continue
            mujoco.mj_multiRay(model, data, np.asarray(p, dtype=float), self._vec, self._group,
                               True, int(body_ids[i]), self._geomid, self._dist, None,
                               self.n_rays, self.range_m)
            hit = (self._geomid >= 0) & (self._dist >= 0) & (self._dist <= self.range_m)
            out.append(p + self.dirs[hit] * self._dist[hit, None])
        return out
