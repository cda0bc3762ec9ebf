"""The seed's "PID": feedback-linearised PD attitude loops, altitude PD(+I), position loop.

Attitude (SEED eq 55-64, 69; model.md 5.1), per axis j in (roll, pitch, yaw) with the seed's
b = (l/Ixx, l/Iyy, 1/Izz) and a = (a1, a3, a5):

    eq64 reading:  U*_j = (1/b_j) (K_j x_dot_j - a_j x x) + W_j (x_d - x)
                   closed loop  x_dd = K_j x_dot + b_j W_j (x_d - x)
    rate reading:  U*_j = K_j x_dot_j - (a_j / b_j) x x + W_j (x_d - x)
                   closed loop  x_dd = b_j K_j x_dot + b_j W_j (x_d - x)

U* is in the seed's units (force for roll and pitch); the moments are U2 = l U*_2, U3 = l U*_3,
U4 = U*_4. Altitude (SEED eq 71-72, z up): U1 = m (g + r_z) / (c(phi) c(theta)),
r_z = kp (z_d - z) + kd (z_d_dot - z_dot) + ki int(z_d - z) + z_d_ddot. Position: the same PID on
x and y gives a desired acceleration, turned into (phi_d, theta_d) by the exact inversion of
model.md 4.2. Anti-windup: an axis integrates only while its error is inside a band, and the
integrals are clamped to their limits.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mjquad.control import kernel
from mjquad.control.base import (
    CompiledLaw,
    Controller,
    as_float,
    check_numbers,
    collective_thrust,
    desired_attitude,
    gain_rows,
    wrap_angle,
)
from mjquad.physics.vehicle import VehicleParams
from mjquad.state import Measurement, Reference

READINGS = ("eq64", "rate")
_FIRST, _SECOND = np.array([1, 0, 0]), np.array([2, 2, 1])


@dataclass(frozen=True)
class PIDGains:
    """Gains of the seed's PID controller (units in the module docstring).

    Attributes:
        reading: How the attitude rate gains K are read (``"eq64"`` or ``"rate"``, model.md 5.3).
        K: Attitude rate gains (roll, pitch, yaw), < 0.
        W: Attitude angle gains (roll, pitch, yaw), > 0.
        z_kp, z_kd, z_ki: Altitude gains, 1/s^2, 1/s, 1/s^3.
        xy_kp, xy_kd, xy_ki: Horizontal position gains, same units.
        max_tilt_rad: Limit on the roll/pitch references.
        z_int_limit_m_s, xy_int_limit_m_s: Anti-windup bounds of the error integrals, m s.
        int_band_m: Integrate an axis only while its error is within this band (THESIS
            Algorithm 2: hold the integral during large transients such as the take-off).
    """

    reading: str
    K: tuple[float, float, float]
    W: tuple[float, float, float]
    z_kp: float
    z_kd: float
    z_ki: float
    xy_kp: float
    xy_kd: float
    xy_ki: float
    max_tilt_rad: float = 0.5
    z_int_limit_m_s: float = 2.0
    xy_int_limit_m_s: float = 2.0
    int_band_m: float = 0.5

    def __post_init__(self) -> None:
        check_numbers(self, "pid")
        if self.reading not in READINGS:
            raise ValueError(f"pid reading must be one of {READINGS}, got {self.reading!r}")
        for name in ("K", "W"):
            if len(getattr(self, name)) != 3:
                raise ValueError(f"pid {name} needs 3 values (roll, pitch, yaw), "
                                 f"got {list(getattr(self, name))}")
        if any(k >= 0 for k in self.K):
            raise ValueError(f"pid K (attitude rate gains) must all be < 0, got {self.K}")
        if any(w <= 0 for w in self.W):
            raise ValueError(f"pid W (attitude angle gains) must all be > 0, got {self.W}")
        for name in ("z_kp", "z_kd", "xy_kp", "xy_kd"):
            if not getattr(self, name) > 0:
                raise ValueError(f"pid {name} must be > 0, got {getattr(self, name)!r}")
        for name in ("z_ki", "xy_ki"):
            if getattr(self, name) < 0:
                raise ValueError(f"pid {name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 < self.max_tilt_rad < np.pi / 2:
            raise ValueError(f"pid max_tilt_rad must be in (0, pi/2), got {self.max_tilt_rad!r}")
        for name in ("z_int_limit_m_s", "xy_int_limit_m_s", "int_band_m"):
            if not getattr(self, name) >= 0:  # (0 turns the integral off)
                raise ValueError(f"pid {name} must be >= 0, got {getattr(self, name)!r}")


class PIDController(CompiledLaw, Controller):
    """The seed's PID, vectorised: row i of the output depends on row i of the inputs only."""

    name = "pid"

    def __init__(self, params: VehicleParams, gains: PIDGains | Sequence[PIDGains], *,
                 compiled: bool = True) -> None:
        """Creates the controller.

        Args:
            params: Vehicle parameters.
            gains: One gain set for every drone, or one per drone (batched tuning).
            compiled: Run :meth:`compute` in the kernels of :mod:`mjquad.control.kernel`
                (loaded or compiled here); False for the numpy reference (same numbers).
        """
        rows = gain_rows(gains, PIDGains, "reading")
        self.params = params
        self.gains = rows[0]
        Ixx, Iyy, Izz = params.inertia_kgm2
        l = params.arm_length_m
        # The seed's b (l inside for roll and pitch) and a coefficients (model.md section 3).
        self.b = np.array([l / Ixx, l / Iyy, 1.0 / Izz])
        self.a = np.array([(Iyy - Izz) / Ixx, (Izz - Ixx) / Iyy, (Ixx - Iyy) / Izz])
        scale = np.array([l, l, 1.0])  # seed units -> moments in N m

        def col(*names: str) -> np.ndarray:  # (rows, len(names))
            return np.array([[getattr(g, n) for n in names] for g in rows], dtype=float)

        K = np.array([g.K for g in rows], dtype=float)
        # U = c_rate x_dot + c_coupling (x_dot_j x_dot_k) + c_angle (x_d - x), per axis.
        self.c_rate = scale * (K / self.b if self.gains.reading == "eq64" else K)
        self.c_coupling = -scale * self.a / self.b
        self.c_angle = scale * np.array([g.W for g in rows], dtype=float)
        self.kp = col("xy_kp", "xy_kp", "z_kp")
        self.kd = col("xy_kd", "xy_kd", "z_kd")
        self.ki = col("xy_ki", "xy_ki", "z_ki")
        self.int_limit = col("xy_int_limit_m_s", "xy_int_limit_m_s", "z_int_limit_m_s")
        self.int_band = col("int_band_m")
        self.max_tilt = col("max_tilt_rad")[:, 0]
        r = len(rows)
        self.gain_table = np.ascontiguousarray(np.hstack([
            self.kp, self.kd, self.ki, self.int_limit, self.int_band, self.max_tilt[:, None],
            np.broadcast_to(self.c_rate, (r, 3)), np.broadcast_to(self.c_coupling, (r, 3)),
            self.c_angle]))  # kernel.PID_COLUMNS
        self.setup_compiled(compiled)
        self.reset(0)

    def reset(self, n_drones: int) -> None:
        self.integral = np.zeros((n_drones, 3))  # int (p_ref - p) dt per axis, m s

    def compute(self, meas: Measurement, ref: Reference, dt_s: float) -> np.ndarray:
        if not (self.compiled and self.fits(meas, ref, self.integral)):
            return self.compute_reference(meas, ref, dt_s)
        n = meas.p_W.shape[0]
        bufs = self.buffers(n, 5)
        m, mg, mg_min = self.mass_terms
        u = np.empty((n, 4))
        args = (dt_s, m, mg, mg_min, self.gain_table, self.integral, bufs[0], bufs[1], u)
        try:
            kernel.pid_position(meas.p_W, meas.v_W, meas.rpy_rad, meas.rpy_rate_radps,
                                ref.p_W, ref.v_W, ref.a_W, ref.yaw_rad, *args)
        except TypeError:  # an input that is not float64: convert and run again
            meas, ref = as_float(meas, ref)
            kernel.pid_position(meas.p_W, meas.v_W, meas.rpy_rad, meas.rpy_rate_radps,
                                ref.p_W, ref.v_W, ref.a_W, ref.yaw_rad, *args)
        self.tilt_angles(bufs)
        kernel.pid_attitude(meas.rpy_rad, ref.yaw_rad, bufs[2], bufs[4], self.gain_table, u)
        return u

    def compute_reference(self, meas: Measurement, ref: Reference, dt_s: float) -> np.ndarray:
        """:meth:`compute` in numpy (the reference implementation of the kernels)."""
        e_p = ref.p_W - meas.p_W
        e_v = ref.v_W - meas.v_W
        self.integral += np.where(np.abs(e_p) < self.int_band, e_p, 0.0) * dt_s
        np.clip(self.integral, -self.int_limit, self.int_limit, out=self.integral)
        a = ref.a_W + self.kp * e_p + self.kd * e_v + self.ki * self.integral
        f_z, phi_d, theta_d = desired_attitude(a, ref.yaw_rad, self.params,
                                               max_tilt_rad=self.max_tilt)
        u = np.empty((e_p.shape[0], 4))
        u[:, 0] = collective_thrust(f_z, meas.rpy_rad)
        u[:, 1:] = self.attitude(meas, np.stack([phi_d, theta_d, ref.yaw_rad], axis=1))
        return u

    def attitude(self, meas: Measurement, rpy_d: np.ndarray, dt_s: float = 0.0) -> np.ndarray:
        """FL-PD attitude law, (N, 3) desired angles -> (N, 3) moments U2..U4 [N m].

        ``dt_s`` is unused: the FL-PD attitude law has no integral state.
        """
        x_dot = meas.rpy_rate_radps
        # Coupling products x4 x6, x2 x6, x2 x4 (pitch*yaw, roll*yaw, roll*pitch rates).
        coupling = x_dot[:, _FIRST] * x_dot[:, _SECOND]
        return (self.c_rate * x_dot + self.c_coupling * coupling
                + self.c_angle * wrap_angle(rpy_d - meas.rpy_rad))
