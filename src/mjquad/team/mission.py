"""Mission references for the team: a take-off step, then straight legs through waypoints."""

from __future__ import annotations

import bisect

import numpy as np

from mjquad.state import Reference


class Mission:
    """Leader reference: climb to ``altitude_m`` at t = 0 (a step), then fly the waypoints.

    The path is the polyline start -> waypoints at the mission altitude, flown at constant
    ``speed_mps`` from ``depart_s`` on, with the velocity as feed-forward; the heading stays
    ``yaw_rad``. With no waypoints the reference is the step alone (the hover experiment).
    """

    def __init__(
        self,
        *,
        start_m: tuple[float, float],
        altitude_m: float,
        waypoints_m: tuple[tuple[float, float], ...] = (),
        speed_mps: float = 1.0,
        depart_s: float = 0.0,
        yaw_rad: float = 0.0,
    ) -> None:
        if not speed_mps > 0:
            raise ValueError(f"mission speed_mps must be > 0, got {speed_mps!r}")
        pts = np.array([start_m, *waypoints_m], dtype=float).reshape(-1, 2)
        self.points = np.column_stack([pts, np.full(len(pts), float(altitude_m))])
        seg = np.diff(self.points, axis=0)
        self.seg_len = np.linalg.norm(seg, axis=1)
        self.cum_len = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.seg_dir = seg / np.maximum(self.seg_len, 1e-12)[:, None]
        self._cum = self.cum_len.tolist()
        self._length = float(self.cum_len[-1])
        self.speed = float(speed_mps)
        self.depart_s = float(depart_s)
        self.yaw_rad = float(yaw_rad)

    @property
    def length_m(self) -> float:
        """Length of the horizontal path, m."""
        return self._length

    @property
    def end_time_s(self) -> float:
        """When the leader's reference reaches the last waypoint, s."""
        return self.depart_s + self.length_m / self.speed

    def leader(self, t_s: float) -> Reference:
        """The leader's reference at time ``t_s`` as a one-row :class:`Reference`."""
        s = float(np.clip((t_s - self.depart_s) * self.speed, 0.0, self.length_m))
        v = np.zeros(3)
        if self.seg_len.size == 0 or s >= self.length_m:
            p = self.points[-1].copy()
        else:
            k = int(np.searchsorted(self.cum_len, s, side="right") - 1)
            k = min(k, self.seg_len.size - 1)
            p = self.points[k] + self.seg_dir[k] * (s - self.cum_len[k])
            if t_s >= self.depart_s:
                v = self.seg_dir[k] * self.speed
        return Reference(p[None], v[None], np.zeros((1, 3)), np.array([self.yaw_rad]))

    def at(self, s_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Point (3,) and unit direction (3,) of the path at arc length ``s_m`` (clamped)."""
        if self.seg_len.size == 0:
            return self.points[0].copy(), np.array([np.cos(self.yaw_rad), np.sin(self.yaw_rad), 0])
        s = min(max(float(s_m), 0.0), self._length)
        k = min(bisect.bisect_right(self._cum, s) - 1, self.seg_len.size - 1)
        return self.points[k] + self.seg_dir[k] * (s - self.cum_len[k]), self.seg_dir[k].copy()

    def leg(self, s_m: float) -> int:
        """Index of the leg that :meth:`at` uses at arc length ``s_m`` in [0, length] (>= 1 leg)."""
        return min(bisect.bisect_right(self._cum, s_m) - 1, self.seg_len.size - 1)

    def project(self, p_xy: np.ndarray, s_from: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Arc length of the nearest path point and the distance to it, for (k, 2) points.

        Only the part of the path from ``s_from`` on is considered.
        """
        p_xy = np.atleast_2d(p_xy)
        if self.seg_len.size == 0:
            d = np.linalg.norm(p_xy - self.points[0, :2], axis=1)
            return np.zeros(len(p_xy)), d
        best_s = np.zeros(len(p_xy))
        best_d = np.full(len(p_xy), np.inf)
        for k in range(self.seg_len.size):
            a = self.points[k, :2]
            u = self.seg_dir[k, :2]
            lo = max(0.0, s_from - self.cum_len[k])
            if lo > self.seg_len[k]:
                continue
            s = np.clip((p_xy - a) @ u, lo, self.seg_len[k])
            d = np.linalg.norm(p_xy - (a + s[:, None] * u), axis=1)
            better = d < best_d
            best_d[better], best_s[better] = d[better], self.cum_len[k] + s[better]
        return best_s, best_d
