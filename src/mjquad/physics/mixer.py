"""Mixer between (U1, U2, U3, U4) and rotor thrusts / speeds, derived from the geometry.

U1 is the collective thrust [N]; U2, U3, U4 the roll, pitch and yaw moments [N m] about the body
axes (the arm length inside, model.md decisions). The matrix comes from the compiled model:
row 0 sums the thrusts along body z, rows 1-3 are ``r_i x a_i T_i`` plus the drag torque
``-s_i (Q/T) a_i T_i``. Nothing is typed in by hand, so the signs follow `os4.xml`.

Saturation priority (documented, vectorised): when the exact allocation would leave a rotor's
thrust range, the collective thrust is kept first (clipped to the feasible range only if it is
infeasible by itself), then roll and pitch, and yaw is given up first. Each of the
roll/pitch part and the yaw part is scaled by the largest factor in [0, 1]
that keeps every rotor within its thrust limits. Inside the limits the round trip is exact.
"""

from __future__ import annotations

import numpy as np

from mjquad.physics import thrust as thrust_poly
from mjquad.physics.vehicle import ROTORS, VehicleParams


class Mixer:
    """Allocates (N, 4) U commands to (N, 4) rotor thrusts and speeds."""

    def __init__(self, params: VehicleParams) -> None:
        self.params = params
        a = params.rotor_axis_B
        moments = np.cross(params.rotor_pos_B, a) - params.drag_ratio_m * params.spin[:, None] * a
        self.matrix = np.vstack([a[:, 2], moments.T])  # (4 U, 4 rotors)
        if abs(np.linalg.det(self.matrix)) < 1e-12:
            raise ValueError(f"rotor geometry gives a singular mixer: {self.matrix.tolist()}")
        self.inverse = np.linalg.inv(self.matrix)
        self.t_min = float(thrust_poly.evaluate(params.thrust_poly, params.speed_range_rpm[0]))
        self.t_max = min(
            float(thrust_poly.evaluate(params.thrust_poly, params.speed_range_rpm[1])),
            params.thrust_max_n,
        )
        self.saturations = 0
        self._inverse = thrust_poly.Inverse(params.thrust_poly, params.speed_range_rpm[1])

    def u_from_thrust(self, thrust_n: np.ndarray) -> np.ndarray:
        """(N, 4) rotor thrusts -> (N, 4) U1..U4."""
        return thrust_n @ self.matrix.T

    def thrust_from_u(self, u: np.ndarray) -> np.ndarray:
        """(N, 4) U1..U4 -> (N, 4) rotor thrusts within limits, with the saturation priority."""
        u = np.asarray(u, dtype=float)
        exact = u @ self.inverse.T
        feasible = np.all((exact >= self.t_min) & (exact <= self.t_max), axis=1)
        if feasible.all():
            return exact
        base = np.clip(u[:, :1] * self.inverse[:, 0], self.t_min, self.t_max)  # (N, 4)
        rp = u[:, 1:3] @ self.inverse[:, 1:3].T
        yaw = u[:, 3:4] * self.inverse[:, 3]
        k_rp = self._scale(base, rp)
        base = base + k_rp[:, None] * rp
        k_yaw = self._scale(base, yaw)
        out = np.clip(base + k_yaw[:, None] * yaw, self.t_min, self.t_max)
        self.saturations += int(np.count_nonzero(~feasible))
        return np.where(feasible[:, None], exact, out)

    def _scale(self, base: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Largest k in [0, 1] per drone with t_min <= base + k delta <= t_max."""
        room = np.where(delta > 0, self.t_max - base, self.t_min - base)
        k = np.divide(room, delta, out=np.ones_like(delta), where=np.abs(delta) > 1e-12)
        return np.clip(k.min(axis=1), 0.0, 1.0)

    def speeds_from_u(self, u: np.ndarray) -> np.ndarray:
        """(N, 4) U -> (N, 4) rotor speed commands [RPM] through the inverse polynomial."""
        return self._inverse(self.thrust_from_u(u))

    @property
    def rotors(self) -> int:
        return ROTORS
