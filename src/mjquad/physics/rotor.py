"""Rotor bank: speed commands -> first-order motor lag -> thrust polynomial and drag torque, for
the whole team."""

from __future__ import annotations

import numpy as np

from mjquad.physics import compiled as compiled_kernels
from mjquad.physics import thrust as thrust_poly
from mjquad.physics.vehicle import ROTORS, VehicleParams


class RotorBank:
    """Rotor speeds of N drones, integrated exactly over each physics step.

    The lag ``dw/dt = (w_cmd - w) / tau`` is discretised exactly for a command held over the
    step: ``w <- w_cmd + (w - w_cmd) * exp(-dt / tau)``. Commands are clipped to the measured
    speed range and every clipped command is counted, never silently extrapolated.

    Args:
        params: Vehicle parameters.
        n_drones: Team size N.
        physics_timestep_s: The step the lag is discretised over, s.
        compiled: :meth:`command` clips in one compiled call
            (:func:`mjquad.physics.compiled.clip_commands`, loaded here); False for the numpy
            reference (the same numbers and count).

    Attributes:
        speed_rpm: Actual rotor speeds, shape (N, 4), RPM.
        cmd_rpm: Commands in force after clipping, shape (N, 4), RPM.
        speed_saturations: Rotor commands that were outside the range and clipped.
        thrust_saturations: Rotor thrusts clipped to the actuator's ctrl range.
    """

    def __init__(self, params: VehicleParams, n_drones: int, physics_timestep_s: float, *,
                 compiled: bool = True) -> None:
        self.params = params
        self.compiled = bool(compiled)
        if self.compiled:
            compiled_kernels.warm_up()
        self.lo_rpm, self.hi_rpm = map(float, params.speed_range_rpm)
        self.alpha = float(np.exp(-physics_timestep_s / params.motor_time_constant_s))
        self.speed_rpm = np.zeros((n_drones, ROTORS))
        self.cmd_rpm = np.zeros((n_drones, ROTORS))
        self.speed_saturations = 0
        self.thrust_saturations = 0

    def reset(self, speed_rpm: np.ndarray) -> None:
        """Sets speeds and commands to ``speed_rpm`` (N, 4) (e.g. hover speed at take-off)."""
        self.speed_rpm[:] = np.clip(speed_rpm, self.lo_rpm, self.hi_rpm)
        self.cmd_rpm[:] = self.speed_rpm
        self.speed_saturations = 0
        self.thrust_saturations = 0

    def command(self, cmd_rpm: np.ndarray) -> None:
        """Sets new speed commands (N, 4) RPM, clipping to the measured range and counting."""
        if (self.compiled and isinstance(cmd_rpm, np.ndarray) and cmd_rpm.dtype == np.float64
                and cmd_rpm.shape == self.cmd_rpm.shape):
            self.speed_saturations += compiled_kernels.clip_commands(
                cmd_rpm, self.lo_rpm, self.hi_rpm, self.cmd_rpm)
            return
        if cmd_rpm.min() >= self.lo_rpm and cmd_rpm.max() <= self.hi_rpm:  # nothing to clip
            self.cmd_rpm[:] = cmd_rpm
            return
        clipped = np.clip(cmd_rpm, self.lo_rpm, self.hi_rpm)
        self.speed_saturations += int(np.count_nonzero(np.abs(clipped - cmd_rpm) > 1e-9))
        self.cmd_rpm[:] = clipped

    def thrust(self, scale: np.ndarray | None = None) -> np.ndarray:
        """Thrust of each rotor at the current speed, (N, 4) N, clipped to the ctrl range.

        Args:
            scale: Optional multiplicative factor per rotor (ground effect), shape (N, 4).
        """
        t = thrust_poly.evaluate(self.params.thrust_poly, self.speed_rpm)
        if scale is not None:
            t *= scale
        if t.max() > self.params.thrust_max_n:
            self.thrust_saturations += int(np.count_nonzero(t > self.params.thrust_max_n))
            np.minimum(t, self.params.thrust_max_n, out=t)
        return t

    def drag_torque(self, scale: np.ndarray | None = None) -> np.ndarray:
        """Magnitude of each rotor's drag torque, (d/b) T0(w) [N m] with T0 the static thrust
        of the polynomial at the current speed, (N, 4).

        Args:
            scale: Optional multiplicative factor per rotor (the inflow's drag-moment change),
                shape (N, 4). The ground effect does not enter: it raises the thrust, not the
                torque.
        """
        q = self.params.drag_ratio_m * thrust_poly.evaluate(self.params.thrust_poly,
                                                            self.speed_rpm)
        if scale is not None:
            q *= scale
        return q

    def speed_rate(self) -> np.ndarray:
        """dw/dt of each rotor, (N, 4), RPM/s."""
        return (self.cmd_rpm - self.speed_rpm) / self.params.motor_time_constant_s

    def advance(self) -> None:
        """Advances the speeds by one physics step under the held command."""
        self.speed_rpm -= self.cmd_rpm
        self.speed_rpm *= self.alpha
        self.speed_rpm += self.cmd_rpm
