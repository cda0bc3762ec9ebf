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

Counters (what really saturates, counted before any clamp, for the drones still flying):
:attr:`Mixer.saturations` counts the drone-steps whose exact allocation left the rotors'
range (the priority scaling acted);
:attr:`Mixer.rotor_saturations` counts the rotor commands whose exact thrust was outside what
the rotor can give, [T(w_min), min(T(w_max), ctrl limit)], and
:attr:`Mixer.last_rotor_saturations` those of the last call. The inverse thrust map never sees
a thrust outside that range, so the rotor bank's speed clipping cannot count them: the task
adds them to its ``rotor_speed_saturations``.
"""

from __future__ import annotations

import numpy as np

from mjquad.physics import compiled as compiled_kernels
from mjquad.physics import thrust as thrust_poly
from mjquad.physics.vehicle import ROTORS, VehicleParams


class Mixer:
    """Allocates (N, 4) U commands to (N, 4) rotor thrusts and speeds.

    Args:
        params: Vehicle parameters.
        compiled: :meth:`speeds_from_u` runs :func:`mjquad.physics.compiled.mix` (loaded or
            compiled here), one call for the team; False for the numpy reference (the same
            numbers and counters).
    """

    def __init__(self, params: VehicleParams, *, compiled: bool = True) -> None:
        self.params = params
        self.compiled = bool(compiled)
        #: Seconds spent compiling or loading the kernels here (0 if already loaded).
        self.kernel_load_s = compiled_kernels.warm_up() if self.compiled else 0.0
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
        self.rotor_saturations = 0
        self.last_rotor_saturations = 0
        self._inverse = thrust_poly.Inverse(params.thrust_poly, params.speed_range_rpm[1])
        self._no_active = np.ones(0, dtype=bool)
        self._counts = np.zeros(2)

    def u_from_thrust(self, thrust_n: np.ndarray) -> np.ndarray:
        """(N, 4) rotor thrusts -> (N, 4) U1..U4."""
        return thrust_n @ self.matrix.T

    def thrust_from_u(self, u: np.ndarray, active: np.ndarray | None = None) -> np.ndarray:
        """(N, 4) U1..U4 -> (N, 4) rotor thrusts within limits, with the saturation priority.

        Args:
            u: Commands, (N, 4).
            active: (N,) bool, the drones whose saturations count (None: all); a drone whose
                motors are cut still gets a command from its controller, but nothing flies it.
        """
        u = np.asarray(u, dtype=float)
        exact = u @ self.inverse.T
        inside = (exact >= self.t_min) & (exact <= self.t_max)
        feasible = np.all(inside, axis=1)
        if feasible.all():
            self.last_rotor_saturations = 0
            return exact
        counted = ~feasible if active is None else ~feasible & active
        self.last_rotor_saturations = int(np.count_nonzero(~inside[counted]))
        self.rotor_saturations += self.last_rotor_saturations
        self.saturations += int(np.count_nonzero(counted))
        base = np.clip(u[:, :1] * self.inverse[:, 0], self.t_min, self.t_max)  # (N, 4)
        rp = u[:, 1:3] @ self.inverse[:, 1:3].T
        yaw = u[:, 3:4] * self.inverse[:, 3]
        k_rp = self._scale(base, rp)
        base = base + k_rp[:, None] * rp
        k_yaw = self._scale(base, yaw)
        out = np.clip(base + k_yaw[:, None] * yaw, self.t_min, self.t_max)
        return np.where(feasible[:, None], exact, out)

    def _scale(self, base: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Largest k in [0, 1] per drone with t_min <= base + k delta <= t_max."""
        room = np.where(delta > 0, self.t_max - base, self.t_min - base)
        k = np.divide(room, delta, out=np.ones_like(delta), where=np.abs(delta) > 1e-12)
        return np.clip(k.min(axis=1), 0.0, 1.0)

    def speeds_from_u(self, u: np.ndarray, active: np.ndarray | None = None) -> np.ndarray:
        """(N, 4) U -> (N, 4) rotor speed commands [RPM] through the inverse polynomial
        (``active`` as in :meth:`thrust_from_u`)."""
        shape = getattr(u, "shape", None)
        if (not self.compiled or shape is None or len(shape) != 2 or shape[1] != 4
                or (active is not None and getattr(active, "shape", None) != shape[:1])):
            return self._inverse(self.thrust_from_u(u, active))
        rpm = np.empty(shape)
        args = (*self.kernel_args(), rpm, self._counts)
        use = active is not None
        try:
            compiled_kernels.mix(u, active if use else self._no_active, use, *args)
        except TypeError:  # not float64 / bool: convert and run again
            act = np.asarray(active if use else self._no_active, bool)
            compiled_kernels.mix(np.asarray(u, float), act, use, *args)
        sat, rotor = self._counts
        self.last_rotor_saturations = int(rotor)
        self.rotor_saturations += self.last_rotor_saturations
        self.saturations += int(sat)
        return rpm

    def kernel_args(self) -> tuple:
        """The constants :func:`mjquad.physics.compiled.mix` takes after ``use_active``:
        inverse matrix, thrust range, polynomial and its inverse's table (the compiled tuning
        step calls the kernel itself)."""
        inv = self._inverse
        return (self.inverse, self.t_min, self.t_max, inv.c, inv.s_grid, inv.w_grid, inv.w_max)

    @property
    def rotors(self) -> int:
        return ROTORS
