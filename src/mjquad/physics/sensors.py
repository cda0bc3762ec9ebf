"""What the controllers see: sensor models and, when any sensor is imperfect, the state
estimator's output (:mod:`mjquad.physics.estimation`). Seeded Generators only.

Sensors of each drone, sampled once per control step (period dt):

* **GNSS** (x, y): the true horizontal position plus white noise, one fix every
  ``gnss_period_steps`` control steps, reaching the estimator ``gnss_latency_steps`` later.
* **Altimeter** (z): the true altitude plus white noise, every control step, no delay (the
  paper's altitude sensor). The vertical channel's position source is the altimeter, as in
  PX4's default (barometric) height reference; the GNSS gives x and y only.
* **Accelerometer**: the specific force f_B = R_WB^T (a_W - g_W) in the body frame, plus a
  constant bias and white noise; a_W is the mean acceleration over the last control period,
  (v_k - v_{k-1}) / dt from MuJoCo's state (an integrating IMU's delta-velocity over the
  period), g_W is the world's gravity from its MJCF. At rest or in hover it reads
  R_WB^T (0, 0, g); in free fall 0.
* **Gyro**: the true body rates plus a constant bias and white noise, integrated into the
  attitude at the control rate.

The estimator fuses, per axis, the position source with the accelerometer (Kalman filter, the
delayed GNSS fused at its measurement time) and integrates the gyro for the attitude. A channel
whose sensors are all perfect (horizontal: GNSS without noise, delay or decimation and a
perfect accelerometer; vertical: a noise-free altimeter and a perfect accelerometer; attitude:
a perfect gyro) returns the true state exactly, so all-perfect sensors reproduce the truth bit
for bit. The filters use the configured noise figures (a filter tuned to its sensors).

The task takes one measurement per control step, at the end of the step (:meth:`observe`), and
the controllers of the next step receive that same one (:meth:`measure`), so the recorded
estimate and the state it estimates are of the same instant.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from mjquad import validate
from mjquad.physics import compiled as compiled_kernels
from mjquad.physics.estimation import AxisKalman, GyroAttitude, rotate
from mjquad.physics.rotations import euler_rates, euler_zyx
from mjquad.state import Measurement, TeamState


class MeasurementSensor:
    """Role: what the controllers see of the team. The default is the truth (perfect sensors).

    :meth:`observe` takes the measurement of the state now and keeps it; the next
    :meth:`measure` returns that one (and forgets it), or takes a fresh one if none is kept.
    Subclasses implement :meth:`sample`; a sensor with noise draws from the generator given
    at :meth:`reset`.

    Attributes:
        compiled: Convert attitudes to Euler angles and rates with the kernels of
            :mod:`mjquad.physics.compiled` (loaded at :meth:`reset`; the same bits as
            :func:`~mjquad.physics.rotations.euler_zyx` and
            :func:`~mjquad.physics.rotations.euler_rates`, the reference, used when False).
    """

    pending: Measurement | None = None
    compiled: bool = True

    def reset(self, rng: np.random.Generator, state: TeamState) -> None:
        """Starts an episode from the (known) initial state."""
        self.pending = None
        if self.compiled:
            compiled_kernels.warm_up()

    def euler(self, q_WB: np.ndarray, w_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Roll, pitch, yaw (N, 3) rad and their rates (N, 3) rad/s of attitudes q_WB (N, 4)
        turning at body rates w_B (N, 3)."""
        if self.compiled and q_WB.ndim == 2 and w_B.shape == (q_WB.shape[0], 3):
            return compiled_kernels.euler_zyx_and_rates(q_WB, w_B)
        rpy = euler_zyx(q_WB)
        return rpy, euler_rates(rpy, w_B)

    def sample(self, state: TeamState, rotor_speed_rpm: np.ndarray) -> Measurement:
        """A new measurement of ``state`` (advances any estimator by one control step)."""
        rpy, rates = self.euler(state.q_WB, state.w_B)
        return Measurement(state.p_W, state.v_W, rpy, rates, state.w_B,
                           rotor_speed_rpm.copy(), state.p_W)

    def observe(self, state: TeamState, rotor_speed_rpm: np.ndarray) -> Measurement:
        """The measurement of the state now; the next :meth:`measure` returns it."""
        if self.pending is None:
            self.pending = self.sample(state, rotor_speed_rpm)
        return self.pending

    def measure(self, state: TeamState, rotor_speed_rpm: np.ndarray) -> Measurement:
        """The controllers' view of the team now (the observed one if there is one)."""
        meas = self.pending if self.pending is not None else self.sample(state,
                                                                          rotor_speed_rpm)
        self.pending = None
        return meas


class PerfectSensors(MeasurementSensor):
    """The true state, exactly."""


class SensorSuite(MeasurementSensor):
    """GNSS, altimeter, accelerometer and gyro of N drones, and their state estimator.

    Args:
        control_dt_s: Sampling period (the controller's), s.
        altitude_noise_std_m: White Gaussian noise on the altitude, m.
        gyro_noise_std_radps: White Gaussian noise on each gyro axis, rad/s.
        gyro_bias_radps: Constant gyro bias (x, y, z), rad/s.
        gnss_noise_std_m: White Gaussian noise on the GNSS's x and y, m.
        gnss_period_steps: Control steps between GNSS fixes (>= 1).
        gnss_latency_steps: Control steps from a fix to the estimator (>= 0).
        accel_noise_std_mps2: White Gaussian noise on each accelerometer axis, per control
            step, m/s^2.
        accel_bias_mps2: Constant accelerometer bias (x, y, z), body frame, m/s^2.
        gravity_W: The world's gravity (from the compiled model), m/s^2; needed when a
            position or velocity channel is estimated.

    The team size and the generator come with :meth:`reset`.

    Raises:
        ValueError: for a negative noise or latency, a period below 1, or no gravity where
            the accelerometer is needed.
    """

    def __init__(self, *, control_dt_s: float, altitude_noise_std_m: float = 0.0,
                 gyro_noise_std_radps: float = 0.0,
                 gyro_bias_radps: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 gnss_noise_std_m: float = 0.0, gnss_period_steps: int = 1,
                 gnss_latency_steps: int = 0, accel_noise_std_mps2: float = 0.0,
                 accel_bias_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 gravity_W: tuple[float, float, float] | None = None) -> None:
        self.n = 0
        self.dt = validate.number("sensor control_dt_s", control_dt_s, above=0.0)
        self.sigma_z = validate.number("sensor altitude_noise_std_m", altitude_noise_std_m,
                                       lo=0.0)
        self.sigma_g = validate.number("sensor gyro_noise_std_radps", gyro_noise_std_radps,
                                       lo=0.0)
        self.bias = validate.vector("sensor gyro_bias_radps", gyro_bias_radps, 3)
        self.sigma_xy = validate.number("sensor gnss_noise_std_m", gnss_noise_std_m, lo=0.0)
        self.period = validate.integer("sensor gnss_period_steps", gnss_period_steps, lo=1)
        self.latency = validate.integer("sensor gnss_latency_steps", gnss_latency_steps, lo=0)
        self.sigma_a = validate.number("sensor accel_noise_std_mps2", accel_noise_std_mps2,
                                       lo=0.0)
        self.bias_a = validate.vector("sensor accel_bias_mps2", accel_bias_mps2, 3)
        accel_perfect = self.sigma_a == 0 and not np.any(self.bias_a)
        #: Which channels are estimated (the others return the truth).
        self.integrate = self.sigma_g > 0 or bool(np.any(self.bias != 0))
        self.est_xy = not (accel_perfect and self.sigma_xy == 0 and self.period == 1
                           and self.latency == 0)
        self.est_z = not (accel_perfect and self.sigma_z == 0)
        if (self.est_xy or self.est_z) and gravity_W is None:
            raise ValueError("the accelerometer needs the world's gravity_W")
        self.g_W = None if gravity_W is None else validate.vector("sensor gravity_W",
                                                                  gravity_W, 3)
        self.attitude = GyroAttitude(self.dt)
        self.horizontal: AxisKalman | None = None
        self.vertical: AxisKalman | None = None
        self.rng: dict[str, np.random.Generator] = {}
        #: Last accelerometer reading, body frame, (N, 3) m/s^2 (None before the second step).
        self.accel_B: np.ndarray | None = None

    @property
    def q_est(self) -> np.ndarray | None:
        """The gyro-integrated attitudes, (N, 4) (propagated to the next control step)."""
        return self.attitude.q_est

    def reset(self, rng: np.random.Generator, state: TeamState) -> None:
        """Starts every estimate at the (known) initial state; one generator per sensor."""
        super().reset(rng, state)
        self.n = n = state.p_W.shape[0]
        self.rng = dict(zip(("gnss", "altimeter", "accel", "gyro"), rng.spawn(4), strict=True))
        self.attitude.reset(state.q_WB)
        self.step = 0
        self.v_prev = None
        self.accel_B = None
        self.fixes: deque[tuple[int, np.ndarray]] = deque()
        self.last_fix = np.full((n, 2), np.nan)
        kw = dict(dt_s=self.dt, accel_noise_std_mps2=self.sigma_a)
        self.horizontal = (AxisKalman(n, 2, meas_noise_std_m=self.sigma_xy,
                                      max_age_steps=self.latency, **kw) if self.est_xy else None)
        self.vertical = (AxisKalman(n, 1, meas_noise_std_m=self.sigma_z, **kw)
                         if self.est_z else None)
        for f, axes in ((self.horizontal, slice(0, 2)), (self.vertical, slice(2, 3))):
            if f is not None:
                f.reset(state.p_W[:, axes], state.v_W[:, axes])

    def accelerometer(self, state: TeamState) -> np.ndarray:
        """Specific force over the last control period, body frame, with bias and noise,
        (N, 3) m/s^2 (updates the velocity it differences against)."""
        a_W = (state.v_W - self.v_prev) / self.dt
        f_B = rotate(state.q_WB, a_W - self.g_W, inverse=True) + self.bias_a
        if self.sigma_a > 0:
            f_B = f_B + self.sigma_a * self.rng["accel"].standard_normal((self.n, 3))
        return f_B

    def sample(self, state: TeamState, rotor_speed_rpm: np.ndarray) -> Measurement:
        """The estimator's view of the team now (advances every sensor by one control step)."""
        n, k = self.n, self.step
        if self.integrate:
            w = state.w_B + self.bias
            if self.sigma_g > 0:
                w = w + self.sigma_g * self.rng["gyro"].standard_normal((n, 3))
            q = self.attitude.step(w)  # integrated up to now; then on over the next step
        else:
            w, q = state.w_B, state.q_WB
        p_est, v_est = state.p_W.copy(), state.v_W.copy()
        p_meas = state.p_W.copy()
        if self.est_xy or self.est_z:
            if self.v_prev is not None:
                self.accel_B = self.accelerometer(state)
                a_W = rotate(q, self.accel_B) + self.g_W
                for f, axes in ((self.horizontal, slice(0, 2)), (self.vertical, slice(2, 3))):
                    if f is not None:
                        f.predict(a_W[:, axes])
            self.v_prev = state.v_W.copy()
        if self.est_xy:
            if k % self.period == 0:
                noise = (self.sigma_xy * self.rng["gnss"].standard_normal((n, 2))
                         if self.sigma_xy > 0 else 0.0)
                self.fixes.append((k + self.latency, state.p_W[:, :2] + noise))
            while self.fixes and self.fixes[0][0] <= k:
                _, fix = self.fixes.popleft()
                self.horizontal.update(fix, age_steps=self.latency)
                self.last_fix = fix
            p_meas[:, :2] = self.last_fix
            p_est[:, :2], v_est[:, :2] = self.horizontal.x[..., 0], self.horizontal.x[..., 1]
        if self.sigma_z > 0:
            p_meas[:, 2] += self.sigma_z * self.rng["altimeter"].standard_normal(n)
        if self.est_z:
            self.vertical.update(p_meas[:, 2:])
            p_est[:, 2], v_est[:, 2] = self.vertical.x[:, 0, 0], self.vertical.x[:, 0, 1]
        self.step = k + 1
        rpy, rates = self.euler(q, w)
        return Measurement(p_est, v_est, rpy, rates, w, rotor_speed_rpm.copy(), p_meas)
