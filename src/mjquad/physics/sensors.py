"""What the controllers measure: a noisy altitude sensor and a gyro whose rates are integrated
into the attitude estimate (seed section 5, "the gyro integration"). Seeded Generator.

The true state stays with the task for the metrics. Noise-free by default; the gyro is
integrated only when it has noise or bias (with a perfect gyro the controllers read the true
attitude, so the default runs are exact).

Assumptions, stated: x, y and all velocities reach the controllers noise-free (in the paper
only altitude is noisy); the altitude rate is the true one, so altitude noise enters the
loop through the proportional term.
"""

from __future__ import annotations

import numpy as np

from mjquad.physics.rotations import euler_rates, euler_zyx
from mjquad.state import Measurement, TeamState


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (N, 4) w, x, y, z quaternions."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=1)


def rotation_quat(w_B: np.ndarray, dt: float) -> np.ndarray:
    """Quaternions of the rotations w_B dt (body frame), (N, 3) rad/s -> (N, 4)."""
    angle = np.linalg.norm(w_B, axis=1) * dt
    half = 0.5 * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(angle[:, None] > 1e-12, w_B * dt / angle[:, None], 0.0)
    return np.column_stack([np.cos(half), axis * np.sin(half)[:, None]])


class MeasurementSensor:
    """Role: what the controllers see of the team. The default is the truth (perfect sensors).

    A sensor with noise draws from the generator given at :meth:`reset`.
    """

    def reset(self, rng: np.random.Generator, state: TeamState) -> None:
        """Starts an episode from the (known) initial state."""

    def measure(self, state: TeamState, rotor_speed_rpm: np.ndarray) -> Measurement:
        """The controllers' view of the team now."""
        rpy = euler_zyx(state.q_WB)
        return Measurement(state.p_W, state.v_W, rpy, euler_rates(rpy, state.w_B), state.w_B,
                           rotor_speed_rpm.copy())


class PerfectSensors(MeasurementSensor):
    """The true state, exactly."""


class SensorSuite(MeasurementSensor):
    """Altitude sensor and gyro of N drones.

    Args:
        control_dt_s: Sampling period (the controller's), s.
        altitude_noise_std_m: White Gaussian noise on the altitude, m.
        gyro_noise_std_radps: White Gaussian noise on each gyro axis, rad/s.
        gyro_bias_radps: Constant gyro bias (x, y, z), rad/s.
    The team size and the generator come with :meth:`reset`.
    """

    def __init__(self, *, control_dt_s: float, altitude_noise_std_m: float = 0.0,
                 gyro_noise_std_radps: float = 0.0,
                 gyro_bias_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        for name, v in (("altitude_noise_std_m", altitude_noise_std_m),
                        ("gyro_noise_std_radps", gyro_noise_std_radps)):
            if not v >= 0:
                raise ValueError(f"sensor {name} must be >= 0, got {v!r}")
        self.n = 0
        self.dt = control_dt_s
        self.sigma_z = float(altitude_noise_std_m)
        self.sigma_g = float(gyro_noise_std_radps)
        self.bias = np.asarray(gyro_bias_radps, dtype=float)
        self.rng: np.random.Generator | None = None
        self.integrate = self.sigma_g > 0 or bool(np.any(self.bias != 0))
        self.q_est: np.ndarray | None = None

    def reset(self, rng: np.random.Generator, state: TeamState) -> None:
        """Starts the attitude estimate at the (known) initial attitude."""
        self.rng = rng
        self.n = state.p_W.shape[0]
        self.q_est = state.q_WB.copy()

    def measure(self, state: TeamState, rotor_speed_rpm: np.ndarray) -> Measurement:
        """The controllers' view of the team now (noisy altitude, integrated gyro)."""
        p = state.p_W.copy()
        if self.sigma_z > 0:
            p[:, 2] += self.sigma_z * self.rng.standard_normal(self.n)
        if self.integrate:
            w = state.w_B + self.bias
            if self.sigma_g > 0:
                w = w + self.sigma_g * self.rng.standard_normal((self.n, 3))
            rpy = euler_zyx(self.q_est)  # integrated up to now; then on over the next step
            q = quat_multiply(self.q_est, rotation_quat(w, self.dt))
            self.q_est = q / np.linalg.norm(q, axis=1, keepdims=True)
        else:
            w = state.w_B
            rpy = euler_zyx(state.q_WB)
        return Measurement(p, state.v_W, rpy, euler_rates(rpy, w), w, rotor_speed_rpm.copy())
