"""Obstacle avoidance: the sensed map, the safety-zone trigger and the half-circle rescue loop.

The leader's mission progress is a :class:`Guide`: normally the arc length along the nominal
path grows at the mission speed. When a sensed obstacle that stands in the team's way comes
within ``zone_radius_m`` of a member (the border of the safety zone), the rescue loop
suspends path tracking and flies a half circle around it, then rejoins the path beyond it
(seed section 4; model.md 6.4). Everything is computed from the sensed points (ray hits):

* the obstacle's extent in the path frame (along-track ``a``, cross-track ``b``), its unseen
  depth assumed at least its seen width until the rays see more;
* the side: where the half circle is smaller (away from the larger cross-track extent);
* the radius: the farthest corner of the extent on that side, plus the margin
  ``clearance + hull radius + max(shield zone, formation half-width) + tracking allowance``,
  so the whole formation, the followers' shield zone included, clears the obstacle;
* re-planned whenever the rays reveal more of the obstacle; obstacles closer together than
  two margins are merged into one; a detour larger than ``max_detour_m`` (a wall) or a
  mission end inside the margin ends the run as ``blocked``.
Altitude is held throughout (the problem is planar, as in the thesis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage

from mjquad.state import Event, Reference
from mjquad.team.mission import Mission


@dataclass(frozen=True)
class AvoidanceConfig:
    """Safety parameters (the scenario's ``[safety]`` table).

    Attributes:
        zone_radius_m: Safety zone radius: the manoeuvre starts when an obstacle is this close.
        clearance_m: Closest a drone's hull may come to an obstacle's surface.
        shield_m: Separating span between the leader and each follower.
        hull_radius_m: Radius of a drone's collision hull.
        allowance_m: Extra margin for tracking error at the manoeuvre's corners.
        max_detour_m: Largest half-circle radius the team will fly before giving up.
        grid_m: Resolution of the obstacle map (hits closer than this are merged).
    """

    zone_radius_m: float = 20.0
    clearance_m: float = 5.0
    shield_m: float = 10.0
    hull_radius_m: float = 0.38
    allowance_m: float = 2.0
    max_detour_m: float = 150.0
    grid_m: float = 0.5


@dataclass
class Detour:
    """A planned half circle: centre, radius, side, the path frame and the progress angle."""

    center: np.ndarray  # (2,) m
    radius: float
    side: float  # +1 left of the path, -1 right
    d: np.ndarray  # (2,) path direction
    n: np.ndarray  # (2,) left normal
    s_center: float  # arc length of the centre's projection on the path
    theta: float  # progress angle in [0, pi]
    theta_end: float  # where the arc is left (pi, or earlier for an end inside the circle)
    points: np.ndarray  # the cluster it was planned from, (k, 2)

    def point(self, theta: float) -> np.ndarray:
        return self.center + self.radius * (-np.cos(theta) * self.d + self.side * np.sin(theta)
                                            * self.n)

    def tangent(self, theta: float) -> np.ndarray:
        return np.sin(theta) * self.d + self.side * np.cos(theta) * self.n


class Guide:
    """The leader's mission progress with rescue manoeuvres (see the module docstring)."""

    def __init__(self, mission: Mission, config: AvoidanceConfig) -> None:
        self.mission = mission
        self.cfg = config
        self.reset()

    def reset(self) -> None:
        self.s = 0.0
        self.mode = "path"  # path | arc | to_end | done | blocked
        self.detour: Detour | None = None
        self.cells: set[tuple[int, int]] = set()
        self.events: list[Event] = []
        self.detours: list[dict] = []
        self.status, self.message = "ok", ""
        self._p = self.mission.points[0].copy()
        self._v = np.zeros(3)
        self._planned_from = 0
        self._clustered_from = -1
        self._cluster_cache: list[np.ndarray] = []
        self._legs: list | None = None
        self._waiting: tuple[float, np.ndarray] | None = None  # (s, the point set at s)

    # ----------------------------------------------------------------------------- inputs

    def observe(self, hits_W: np.ndarray) -> None:
        """Adds sensed points (k, 3) to the map (planar, quantised to ``grid_m``)."""
        if len(hits_W):
            q = np.round(np.asarray(hits_W)[:, :2] / self.cfg.grid_m).astype(int)
            self.cells.update(map(tuple, q.tolist()))

    @property
    def map_points(self) -> np.ndarray:
        """All sensed obstacle points so far, (P, 2) m."""
        if not self.cells:
            return np.zeros((0, 2))
        return np.array(sorted(self.cells), dtype=float) * self.cfg.grid_m

    def advance(self, t: float, dt: float, members_W: np.ndarray, half_width_m: float) -> None:
        """One control step of progress; ``members_W`` are the positions the leader knows."""
        if self.mode in ("blocked", "done"):
            self._v = np.zeros(3)  # hold where the mission ended or stopped
            return
        if t < self.mission.depart_s:
            self._set_path_point()
            self._v = np.zeros(3)  # waiting for the departure time
            return
        margin = (self.cfg.clearance_m + self.cfg.hull_radius_m + self.cfg.allowance_m
                  + max(self.cfg.shield_m, half_width_m))
        self._check_obstacles(t, members_W, margin)
        if self.mode == "blocked":
            return
        step = self.mission.speed * dt
        if self.mode in ("path", "approach"):
            self.s = min(self.s + step, self.mission.length_m)
            self._set_path_point()
            det = self.detour
            if self.mode == "approach" and self.s >= det.s_center - det.radius:
                self.mode = "arc"
                det.theta = 0.0
            elif self.s >= self.mission.length_m:
                self.mode = "done"
        elif self.mode == "arc":
            det = self.detour
            det.theta = min(det.theta + step / det.radius, det.theta_end)
            p = det.point(det.theta)
            self._p = np.array([p[0], p[1], self.mission.points[0, 2]])
            self._v = np.append(det.tangent(det.theta) * self.mission.speed, 0.0)
            if det.theta >= det.theta_end - 1e-12:
                self._leave_arc(t)
        elif self.mode == "to_end":
            end = self.mission.points[-1]
            delta = end[:2] - self._p[:2]
            dist = float(np.linalg.norm(delta))
            if dist <= step:
                self._p = end.copy()
                self._v = np.zeros(3)
                self.mode = "done"
            else:
                p = self._p.copy()  # (never in place: a leader message may hold it)
                p[:2] += delta / dist * step
                self._p = p
                self._v = np.append(delta / dist * self.mission.speed, 0.0)

    def advance_on_path(self, t: float, dt: float) -> bool:
        """:meth:`advance` in its common cases, cheaper: waiting for the departure, done, or on
        the path with no obstacle mapped (then no member's position matters). Returns False,
        and does nothing, in any other case (call :meth:`advance`)."""
        if self.mode == "done":
            self._v = np.zeros(3)  # as advance: hold where the mission ended
            return True
        if self.mode == "path" and t < self.mission.depart_s:
            w = self._waiting  # the point at s does not move while s does not
            if w is None or w[0] != self.s or w[1] is not self._p:
                self._set_path_point()
                self._waiting = (self.s, self._p)
            self._v = np.zeros(3)  # as advance: waiting for the departure time
            return True
        if self.mode != "path" or self.cells or self._clustered_from != 0:
            return False
        m = self.mission
        legs = self._legs
        if legs is None:  # per leg: its start and start arc length, direction, velocity
            legs = self._legs = [(m.points[k].tolist(), m.seg_dir[k].tolist(),
                                  float(m.cum_len[k]), m.seg_dir[k] * m.speed)
                                 for k in range(m.seg_len.size)]
        if not legs:
            return False
        length = m.length_m
        self.s = s = min(self.s + m.speed * dt, length)
        # Mission.at(s) (s is within [0, length]) and _set_path_point, on floats.
        (x, y, z), (dx, dy, dz), c, v = legs[m.leg(s)]
        ds = s - c
        self._p = np.array([x + dx * ds, y + dy * ds, z + dz * ds])
        if s < length:
            self._v = v
        else:
            self._v = np.zeros(3)
            self.mode = "done"
        return True

    @property
    def p_W(self) -> np.ndarray:
        """The leader's reference position now, (3,) m (never changed in place)."""
        return self._p

    @property
    def v_W(self) -> np.ndarray:
        """Its velocity, (3,) m/s (never changed in place)."""
        return self._v

    def leader(self, t: float) -> Reference:
        """The leader's reference now (same form as :meth:`Mission.leader`)."""
        return Reference(self._p[None].copy(), self._v[None].copy(), np.zeros((1, 3)),
                         np.array([self.mission.yaw_rad]))

    # ----------------------------------------------------------------------------- planning

    def _set_path_point(self) -> None:
        p, d = self.mission.at(self.s)
        self._p = p
        moving = self.mode in ("path", "approach") and self.s < self.mission.length_m
        self._v = d * self.mission.speed if moving else np.zeros(3)

    def _clusters(self, gap: float) -> list[np.ndarray]:
        pts = self.map_points
        if len(pts) == 0:
            return []
        if len(pts) == 1:
            return [pts]
        labels = fcluster(linkage(pts, method="single"), t=gap, criterion="distance")
        return [pts[labels == k] for k in np.unique(labels)]

    def _check_obstacles(self, t: float, members_W: np.ndarray, margin: float) -> None:
        if len(self.cells) != self._clustered_from:
            self._clustered_from = len(self.cells)
            self._cluster_cache = self._clusters(2.0 * margin)
        corridor = margin - self.cfg.allowance_m
        for pts in self._cluster_cache:
            if self.mode in ("arc", "approach") and self._same(pts):
                if len(pts) != len(self.detour.points):  # the rays saw more of it
                    self._plan(t, pts, margin, replan=True)
                continue
            if self.mode != "path":
                continue
            s_near, d_near = self.mission.project(pts)
            ahead = s_near.max() > self.s
            if not ahead or not np.any(d_near < corridor):
                continue  # behind the leader, or beside the way with room to pass
            # (No member known, e.g. a leader that failed itself: nobody is near it.)
            dist = np.linalg.norm(members_W[:, None, :2] - pts[None], axis=-1).min(
                initial=np.inf)
            if dist <= self.cfg.zone_radius_m:
                self._plan(t, pts, margin, replan=False)
                if self.mode == "blocked":
                    return

    def _same(self, pts: np.ndarray) -> bool:
        """Whether a cluster contains the points the current detour was planned from."""
        det = self.detour
        return det is not None and bool(
            np.linalg.norm(pts[:, None] - det.points[None, :1], axis=-1).min() < 1e-6)

    def _plan(self, t: float, pts: np.ndarray, margin: float, *, replan: bool) -> None:
        s0, _ = self.mission.project(pts.mean(axis=0)[None])
        origin, d3 = self.mission.at(float(s0[0]))
        d = d3[:2] / np.linalg.norm(d3[:2])
        n = np.array([-d[1], d[0]])
        rel = pts - origin[:2]
        a, b = rel @ d, rel @ n
        a_min, a_seen, b_min, b_max = a.min(), a.max(), b.min(), b.max()
        a_max = max(a_seen, a_min + max(b_max - b_min, 1.0))  # unseen depth >= seen width
        a_c = 0.5 * (a_min + a_max)
        half = 0.5 * (a_max - a_min)
        radii = {side: float(np.hypot(half, max(0.0, side * (b_max if side > 0 else b_min))))
                 + margin for side in (1.0, -1.0)}
        side = 1.0 if radii[1.0] <= radii[-1.0] else -1.0
        if replan and self.detour is not None:
            side = self.detour.side  # never switch sides mid-manoeuvre
        radius = radii[side]
        center = origin[:2] + a_c * d
        s_center = float(s0[0]) + a_c
        if radius > self.cfg.max_detour_m:
            self._block(t, f"obstacle needs a {radius:.0f} m detour (> max_detour_m = "
                        f"{self.cfg.max_detour_m:g} m): the way is blocked")
            return
        theta_end = np.pi
        end_s = self.mission.length_m
        if s_center + radius > end_s:  # the mission ends inside the circle
            end_rel = self.mission.points[-1, :2] - origin[:2]
            ea, eb = end_rel @ d, end_rel @ n
            # Only the leader has to reach the end: its own margin, against what was seen.
            own = self.cfg.clearance_m + self.cfg.hull_radius_m
            inside = (a_min - own <= ea <= a_seen + own and b_min - own <= eb <= b_max + own)
            if inside:
                self._block(t, "the mission's end lies within the obstacle's clearance")
                return
            theta_end = float(np.arccos(np.clip(-(ea - a_c) / radius, -1.0, 1.0)))
        here = self._p[:2] - center
        if replan and self.mode == "arc":  # keep the angular progress around the new centre
            theta = float(np.clip(np.arctan2(side * (here @ n), -(here @ d)), 0.0, np.pi))
            mode = "arc"
        elif here @ d < -radius:  # not at the circle yet: keep to the path until its entry
            theta, mode = 0.0, "approach"
        else:  # already inside the circle's span: step out sideways onto the arc
            theta, mode = float(np.arccos(np.clip(-(here @ d) / radius, -1.0, 1.0))), "arc"
        self.detour = Detour(center, radius, side, d, n, s_center, theta, theta_end, pts)
        self.mode = mode
        record = {"t_s": t, "center_m": center.tolist(), "radius_m": radius, "side": side,
                  "direction": d.tolist(), "theta_start": theta, "theta_end": theta_end,
                  "replans": 0}
        if replan and self.detours:
            last = self.detours[-1]
            last.update(center_m=center.tolist(), radius_m=radius, theta_end=theta_end,
                        direction=d.tolist(), replans=last["replans"] + 1)
            return
        self.detours.append(record)
        self.events.append(Event(t, "rescue", None,
                                 f"obstacle sensed within the {self.cfg.zone_radius_m:g} m "
                                 f"safety zone: half circle of radius {radius:.1f} m to the "
                                 f"{'left' if side > 0 else 'right'}"))

    def _leave_arc(self, t: float) -> None:
        det = self.detour
        if det.theta_end < np.pi:
            self.mode = "to_end"
        else:
            self.s = min(det.s_center + det.radius, self.mission.length_m)
            self.mode = "path"
        self.events.append(Event(t, "rejoin", None, "rescue manoeuvre done, back on the "
                                 "nominal path" if self.mode == "path" else
                                 "rescue manoeuvre done, heading for the mission's end"))
        self.detour = None

    def _block(self, t: float, message: str) -> None:
        self.mode = "blocked"
        self.status, self.message = "blocked", f"t={t:.2f} s: {message}"
        self._v = np.zeros(3)
        self.events.append(Event(t, "blocked", None, message))
