"""Backstepping control, vectorised over the team (model.md section 4).

Attitude, two variants (``variant`` in the gain file), per axis with the reference r(t) and its
derivatives r_d, r_dd (below):

* ``bouabdallah`` (THESIS eq 4.28-4.38, model.md 4.1): z1 = r - x, z2 = x_dot - r_d - alpha1 z1,
  U = I (r_dd + z1 - f(x) - alpha1 (z2 + alpha1 z1) - alpha2 z2), where f collects the body-gyro
  coupling (a1 theta_dot psi_dot, ...) and the rotor gyroscopic term computed from the
  *measured* rotor speeds. Along the control-oriented model V = (z1^2 + z2^2)/2 has
  V_dot = -alpha1 z1^2 - alpha2 z2^2 for any smooth reference (the thesis sets r_d = r_dd = 0,
  which holds only for constant references).
* ``integral`` (the seed's eq 74-77, model.md 4.4): e = r - x, e_dot = r_d - x_dot,
  z1 = k1 e + k2 int(e), with U = I (r_dd + K_P e + K_I int(e) + K_D e_dot - f(x)),
  K_P = k1^2 + c1 k2/k1 + c1 c2 + c2 k2/k1, K_I = k1 k2 + c1 c2 k2/k1, K_D = c1 + k2/k1 + c2.

The attitude references: the position loop commands (phi_c, theta_c) every control step and
the reference source the heading psi_c, none with known derivatives. Each goes through the
critically damped command filter of :mod:`mjquad.control.command_filter` (natural frequency
``reference_filter_radps``), and the law tracks the filter's output r with the filter's exact
r_d and r_dd (command-filtered backstepping). ``reference_filter_radps = 0`` gives r = c and
r_d = r_dd = 0: the thesis's constant-reference law.

Altitude and x/y: the full-state extension of model.md 4.2, z7 = z_d - z, z8 = z_dot - z_d_dot -
alpha7 z7, U1 = m (g + z7 - alpha7 (z8 + alpha7 z7) - alpha8 z8 + z_d_ddot) / (c(phi) c(theta));
the same recursion on x and y gives the desired horizontal acceleration, turned into
(phi_c, theta_c) by the exact inversion of model.md 4.2. These use the reference's own
velocity and acceleration.

Units: U2, U3, U4 are moments in N m (the arm length inside), so b = 1/I per axis. Our spins
(rotors 1 and 3 counter-clockwise) give the rotor momentum h = Jr H e_z, H = sum_i s_i Omega_i,
and the gyroscopic torque -w x h: roll gets -Jr H q, pitch +Jr H p (the thesis's a2, a4 terms
with its Omega_r = -H).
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
from mjquad.control.command_filter import CommandFilter
from mjquad.physics.aero import RPM_TO_RADPS
from mjquad.physics.vehicle import VehicleParams
from mjquad.state import Measurement, Reference

VARIANTS = ("bouabdallah", "integral")


@dataclass(frozen=True)
class BacksteppingGains:
    """Backstepping gains.

    Attributes:
        variant: Attitude law, one of :data:`VARIANTS`.
        alpha: alpha1..alpha12 (1/s): attitude roll (1, 2), pitch (3, 4), yaw (5, 6) for the
            ``bouabdallah`` variant; altitude (7, 8) and x, y (9-12) for both.
        k1, k2, c1, c2: The seed's integral variant, per axis (roll, pitch, yaw); > 0.
        max_tilt_rad: Limit on the roll/pitch references.
        int_limit_rad_s: Anti-windup bound of the attitude error integrals, rad s.
        reference_filter_radps: Natural frequencies of the attitude command filters (roll,
            pitch, yaw), rad/s; 0 for none on that axis (the constant-reference law, no
            reference derivatives).
    """

    variant: str
    alpha: tuple[float, ...]
    k1: tuple[float, float, float] = (1.0, 1.0, 1.0)
    k2: tuple[float, float, float] = (0.5, 0.5, 0.5)
    c1: tuple[float, float, float] = (10.0, 10.0, 2.0)
    c2: tuple[float, float, float] = (2.0, 2.0, 2.0)
    max_tilt_rad: float = 0.35
    int_limit_rad_s: float = 0.5
    reference_filter_radps: tuple[float, float, float] = (6.0, 6.0, 20.0)

    def __post_init__(self) -> None:
        check_numbers(self, "backstepping")
        if self.variant not in VARIANTS:
            raise ValueError(f"backstepping variant must be one of {VARIANTS}, "
                             f"got {self.variant!r}")
        if len(self.alpha) != 12 or any(a <= 0 for a in self.alpha):
            raise ValueError(f"backstepping alpha must be 12 numbers > 0, got {list(self.alpha)}")
        for name in ("k1", "k2", "c1", "c2"):
            v = getattr(self, name)
            if len(v) != 3 or any(x <= 0 for x in v):
                raise ValueError(f"backstepping {name} must be 3 numbers > 0, got {list(v)}")
        if not 0 < self.max_tilt_rad < np.pi / 2:
            raise ValueError(f"backstepping max_tilt_rad must be in (0, pi/2), "
                             f"got {self.max_tilt_rad!r}")
        if not self.int_limit_rad_s >= 0:
            raise ValueError(f"backstepping int_limit_rad_s must be >= 0, "
                             f"got {self.int_limit_rad_s!r}")
        wn = self.reference_filter_radps
        if len(wn) != 3 or not all(0 <= x < np.inf for x in wn):
            raise ValueError(f"backstepping reference_filter_radps must be 3 numbers >= 0, "
                             f"got {list(wn)}")

    def integral_pid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K_P, K_I, K_D) per axis of the seed's integral variant (SEED eq 75)."""
        k1, k2, c1, c2 = (np.asarray(getattr(self, n)) for n in ("k1", "k2", "c1", "c2"))
        kp = k1**2 + c1 * k2 / k1 + c1 * c2 + c2 * k2 / k1
        ki = k1 * k2 + c1 * c2 * k2 / k1
        kd = c1 + k2 / k1 + c2
        return kp, ki, kd


class BacksteppingController(CompiledLaw, Controller):
    """Backstepping for the whole team; row i of the output depends on row i of the inputs."""

    name = "backstepping"

    def __init__(self, params: VehicleParams,
                 gains: BacksteppingGains | Sequence[BacksteppingGains], *,
                 compiled: bool = True) -> None:
        """Creates the controller.

        Args:
            params: Vehicle parameters.
            gains: One gain set for every drone, or one per drone (batched tuning).
            compiled: Run :meth:`compute` in the kernels of :mod:`mjquad.control.kernel`
                (loaded or compiled here); False for the numpy reference (same numbers).
        """
        rows = gain_rows(gains, BacksteppingGains, "variant")
        self.params = params
        self.gains = rows[0]
        I = np.asarray(params.inertia_kgm2, float)
        Ixx, Iyy, Izz = I
        self.inertia = I
        self.a = np.array([(Iyy - Izz) / Ixx, (Izz - Ixx) / Iyy, (Ixx - Iyy) / Izz])
        al = np.array([g.alpha for g in rows], dtype=float)  # (rows, 12)
        self.att_a, self.att_b = al[:, [0, 2, 4]], al[:, [1, 3, 5]]
        self.pos_a = al[:, [8, 10, 6]]
        self.pos_b = al[:, [9, 11, 7]]
        pid = [g.integral_pid() for g in rows]
        self.kp_int, self.ki_int, self.kd_int = (np.array([p[k] for p in pid]) for k in range(3))
        self.max_tilt = np.array([g.max_tilt_rad for g in rows])
        self.int_limit = np.array([[g.int_limit_rad_s] for g in rows])
        # Rotor momentum per RPM of each rotor: Jr s_i, in N m s / RPM.
        self.h_per_rpm = params.rotor_inertia_kgm2 * RPM_TO_RADPS * params.spin
        self.filter = CommandFilter(np.array([g.reference_filter_radps for g in rows]))
        r = len(rows)
        self._table_head = np.hstack([  # kernel.BS_COLUMNS without the filter's transition
            self.pos_a, self.pos_b, self.max_tilt[:, None], self.att_a, self.att_b,
            self.kp_int, self.ki_int, self.kd_int, self.int_limit,
            np.broadcast_to(self.filter.wn, (r, 3)), np.broadcast_to(self.filter.wn_safe, (r, 3)),
            np.broadcast_to(self.filter.off, (r, 3))])
        self._table_dt: float | None = None
        self.gain_table = self._table_head
        self.setup_compiled(compiled)
        self.reset(0)

    def reset(self, n_drones: int) -> None:
        self.integral = np.zeros((n_drones, 3))  # attitude error integrals, rad s
        self.filter.reset()

    def compute(self, meas: Measurement, ref: Reference, dt_s: float) -> np.ndarray:
        if not (self.compiled and self.fits(meas, ref, self.integral)
                and meas.rotor_speed_rpm.shape == (meas.p_W.shape[0], 4)):
            return self.compute_reference(meas, ref, dt_s)
        n = meas.p_W.shape[0]
        self.table_for(dt_s)
        bufs = self.buffers(n, 8)
        m, mg, mg_min = self.mass_terms
        u = np.empty((n, 4))
        args = (m, mg, mg_min, self.gain_table, self.inertia, self.a, self.h_per_rpm, bufs[0],
                bufs[1], u)
        try:
            kernel.backstepping_position(meas.p_W, meas.v_W, meas.rpy_rad, meas.rpy_rate_radps,
                                         meas.rotor_speed_rpm, ref.p_W, ref.v_W, ref.a_W,
                                         ref.yaw_rad, *args)
        except TypeError:  # an input that is not float64: convert and run again
            meas, ref = as_float(meas, ref)
            kernel.backstepping_position(meas.p_W, meas.v_W, meas.rpy_rad, meas.rpy_rate_radps,
                                         meas.rotor_speed_rpm, ref.p_W, ref.v_W, ref.a_W,
                                         ref.yaw_rad, *args)
        self.tilt_angles(bufs)
        started, *filter_state = self.filter.state(n)
        kernel.backstepping_attitude(meas.rpy_rad, meas.rpy_rate_radps, ref.yaw_rad, bufs[2],
                                     bufs[4], bufs[0], dt_s, self.gain_table, self.inertia,
                                     started, self.gains.variant == "integral", *filter_state,
                                     self.integral, u)
        return u

    def table_for(self, dt_s: float) -> np.ndarray:
        """The kernels' gain table (:data:`~mjquad.control.kernel.BS_COLUMNS`) for a control
        period of ``dt_s``: the command filter's transition over it comes from numpy, once per
        period length."""
        if self._table_dt != dt_s:
            r = self._table_head.shape[0]
            phi = [np.broadcast_to(p, (r, 3)) for p in self.filter.transition(dt_s)]
            self.gain_table = np.ascontiguousarray(np.hstack([self._table_head, *phi]))
            self._table_dt = dt_s
        return self.gain_table

    def compute_reference(self, meas: Measurement, ref: Reference, dt_s: float) -> np.ndarray:
        """:meth:`compute` in numpy (the reference implementation of the kernels)."""
        # Position and altitude (model.md 4.2): z_a = p_d - p, z_b = v - v_d - alpha_a z_a.
        za = ref.p_W - meas.p_W
        zb = meas.v_W - ref.v_W - self.pos_a * za
        acc = ref.a_W + za - self.pos_a * (zb + self.pos_a * za) - self.pos_b * zb
        f_z, phi_d, theta_d = desired_attitude(acc, ref.yaw_rad, self.params,
                                               max_tilt_rad=self.max_tilt)
        u = np.empty((za.shape[0], 4))
        u[:, 0] = collective_thrust(f_z, meas.rpy_rad)
        rpy_d = np.stack([phi_d, theta_d, ref.yaw_rad], axis=1)
        u[:, 1:] = self.attitude(meas, rpy_d, dt_s)
        return u

    def coupling(self, meas: Measurement) -> np.ndarray:
        """f(x) per axis: body-gyro products and the rotor gyroscopic term, (N, 3) rad/s^2."""
        xd = meas.rpy_rate_radps
        H = meas.rotor_speed_rpm @ self.h_per_rpm  # Jr * sum s_i Omega_i, N m s
        f = self.a * xd[:, [1, 0, 0]] * xd[:, [2, 2, 1]]
        f[:, 0] -= H * xd[:, 1] / self.inertia[0]
        f[:, 1] += H * xd[:, 0] / self.inertia[1]
        return f

    def attitude(self, meas: Measurement, rpy_d: np.ndarray, dt_s: float) -> np.ndarray:
        """Attitude moments U2..U4 [N m] for commanded angles ``rpy_d`` (N, 3), through the
        command filter (its state advances one period ``dt_s``)."""
        r, r_d, r_dd = self.filter(rpy_d, dt_s)
        e = wrap_angle(r - meas.rpy_rad)
        e_dot = r_d - meas.rpy_rate_radps
        f = self.coupling(meas)
        if self.gains.variant == "bouabdallah":
            z2 = -e_dot - self.att_a * e
            v = r_dd + e - self.att_a * (z2 + self.att_a * e) - self.att_b * z2
        else:
            self.integral += e * dt_s
            np.clip(self.integral, -self.int_limit, self.int_limit, out=self.integral)
            v = r_dd + self.kp_int * e + self.ki_int * self.integral + self.kd_int * e_dot
        return self.inertia * (v - f)

    def lyapunov(self, meas: Measurement, rpy_d: np.ndarray | None = None,
                 rpy_d_dot: np.ndarray | None = None) -> np.ndarray:
        """V = (z1^2 + z2^2) / 2 per drone and axis of the ``bouabdallah`` law, (N, 3).

        Args:
            meas: The measurement.
            rpy_d: Reference angles (N, 3); None for the command filter's current reference
                (the one the last :meth:`attitude` call tracked).
            rpy_d_dot: Their rates (N, 3); None for zero with ``rpy_d`` given, else the
                filter's.
        """
        if rpy_d is None:
            rpy_d, rpy_d_dot = self.filter.r, self.filter.r_d
        elif rpy_d_dot is None:
            rpy_d_dot = np.zeros_like(meas.rpy_rate_radps)
        z1 = wrap_angle(rpy_d - meas.rpy_rad)
        z2 = meas.rpy_rate_radps - rpy_d_dot - self.att_a * z1
        return 0.5 * (z1**2 + z2**2)
