"""Action modes of the learning environments: rotor speeds, collective thrust + body rates, or
U1..U4, each with physical bounds derived from the vehicle, and a [-1, 1] normalisation.

* ``"rpm"``: four rotor speed commands per drone [RPM], within the model's speed range; they
  reach the task through its own action path (no controller).
* ``"u"``: U1 [N] collective thrust, U2..U4 [N m] roll, pitch and yaw moments. U1 spans the
  four rotors' thrust range; each moment bound is the largest moment the mixer can give about
  that axis alone at hover thrust, so a command inside the box never saturates a rotor by
  itself. The task's mixer allocates them (saturation priority in :mod:`mjquad.physics.mixer`).
* ``"thrust_rates"``: U1 [N] and body rates p, q, r [rad/s], flown by :class:`RateLoop`, a rate
  controller derived from the inertia and the rotor lag (the ``Controller`` role, so the task
  runs it with the same measurement the agent observed).

The normalised form maps a in [-1, 1] affinely onto [low, high]: x = low + (a + 1) (high - low) / 2.
Finite actions outside the box are clipped to it; NaN or infinite ones are refused
(:func:`as_action`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjquad import validate
from mjquad.control.base import Controller, wrap_angle
from mjquad.physics import thrust as thrust_poly
from mjquad.physics.mixer import Mixer
from mjquad.physics.vehicle import VehicleParams
from mjquad.state import Measurement, Reference

ACTION_MODES = ("rpm", "thrust_rates", "u")

#: Default body-rate limits of ``thrust_rates`` (roll, pitch, yaw), rad/s.
MAX_RATE_RADPS = (3.0, 3.0, 2.0)


@dataclass(frozen=True)
class ActionMode:
    """One drone's action box in physical units.

    Attributes:
        name: One of :data:`ACTION_MODES`.
        low: Lower bounds of the four components, (4,).
        high: Upper bounds, (4,).
        labels: Name and unit of each component.
    """

    name: str
    low: np.ndarray
    high: np.ndarray
    labels: tuple[str, str, str, str]

    def to_physical(self, a: np.ndarray) -> np.ndarray:
        """Normalised actions (..., 4) in [-1, 1] -> physical units (clipped to the box)."""
        a = np.clip(np.asarray(a, dtype=float), -1.0, 1.0)
        return self.low + 0.5 * (a + 1.0) * (self.high - self.low)

    def to_normalized(self, x: np.ndarray) -> np.ndarray:
        """Physical actions (..., 4) -> [-1, 1] (the inverse of :meth:`to_physical`)."""
        x = np.clip(np.asarray(x, dtype=float), self.low, self.high)
        return 2.0 * (x - self.low) / (self.high - self.low) - 1.0

    def clip(self, x: np.ndarray) -> np.ndarray:
        """Physical actions (..., 4) clipped to the box."""
        return np.clip(np.asarray(x, dtype=float), self.low, self.high)


def as_action(action, shapes: tuple[tuple[int, ...], ...], who: str = "action") -> np.ndarray:
    """``action`` as a float array of the first of ``shapes``, checked: real numbers, one of
    ``shapes`` exactly (no broadcasting, no silent reshape of another layout), all finite.

    Raises:
        ValueError: naming ``who``, the shape or the non-finite entries.
    """
    if type(action) is np.ndarray and action.dtype == np.float64 and action.shape in shapes:
        a = action.reshape(shapes[0])  # the common case: a float array of the right shape
        if np.isfinite(a.sum()) or np.isfinite(a).all():  # (a huge sum may overflow)
            return a
    try:
        a = np.asarray(action)
    except Exception as e:  # (ragged lists and the like)
        raise ValueError(f"{who} must be an array of numbers, got {action!r:.60}: {e}") from None
    if a.dtype.kind not in "biuf":
        raise ValueError(f"{who} must be real numbers, got dtype {a.dtype} ({action!r:.60})")
    if a.shape not in shapes:
        raise ValueError(f"{who} must have shape {' or '.join(map(str, shapes))}, got "
                         f"{a.shape}")
    a = a.astype(float).reshape(shapes[0])
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a)).tolist()
        raise ValueError(f"{who} must be finite numbers: not at {bad[:8]}")
    return a


def moment_limits_nm(mixer: Mixer, params: VehicleParams) -> np.ndarray:
    """Largest |U2|, |U3|, |U4| [N m] the mixer gives about one axis alone at hover thrust."""
    hover = mixer.inverse[:, 0] * params.mass_kg * params.gravity_mps2  # (4,) rotor thrusts
    out = np.empty(3)
    for k in range(1, 4):
        col = mixer.inverse[:, k]
        room = np.where(col > 0, mixer.t_max - hover, hover - mixer.t_min)
        with np.errstate(divide="ignore"):
            out[k - 1] = float(np.min(np.where(np.abs(col) > 1e-12, room / np.abs(col), np.inf)))
    return out


def make_mode(name: str, params: VehicleParams, *,
              max_rate_radps: tuple[float, float, float] = MAX_RATE_RADPS) -> ActionMode:
    """The named action mode's box for this vehicle.

    Raises:
        ValueError: for an unknown mode or non-positive rate limits (the message names them).
    """
    if name not in ACTION_MODES:
        raise ValueError(f"action = {name!r}: must be one of {', '.join(ACTION_MODES)}")
    mixer = Mixer(params)
    u1 = (4.0 * mixer.t_min, 4.0 * mixer.t_max)
    if name == "rpm":
        lo, hi = params.speed_range_rpm
        return ActionMode(name, np.full(4, lo), np.full(4, hi),
                          ("rotor0 [RPM]", "rotor1 [RPM]", "rotor2 [RPM]", "rotor3 [RPM]"))
    if name == "u":
        m = moment_limits_nm(mixer, params)
        return ActionMode(name, np.array([u1[0], *-m]), np.array([u1[1], *m]),
                          ("U1 [N]", "U2 [N m]", "U3 [N m]", "U4 [N m]"))
    rates = validate.vector("max_rate_radps", max_rate_radps, 3)
    if not np.all(rates > 0):
        raise ValueError(f"max_rate_radps = {list(np.ravel(rates))}: must be three rates > 0")
    return ActionMode(name, np.array([u1[0], *-rates]), np.array([u1[1], *rates]),
                      ("U1 [N]", "p [rad/s]", "q [rad/s]", "r [rad/s]"))


class ActionController(Controller):
    """The ``Controller`` role fed by the agent: returns U (N, 4) from the latest action.

    Mode ``"u"`` returns the action itself; ``"thrust_rates"`` keeps U1 and flies the rates
    with :class:`RateLoop`. :attr:`latest` is set by the environment before each step.

    Args:
        mode: ``"u"`` or ``"thrust_rates"``.
        params: Vehicle parameters.
        rate_loop: The rate controller (``thrust_rates``); built from ``params`` if None.
    """

    name = "action"

    def __init__(self, mode: str, params: VehicleParams, rate_loop: RateLoop | None = None
                 ) -> None:
        if mode not in ("u", "thrust_rates"):
            raise ValueError(f"ActionController mode = {mode!r}: must be 'u' or 'thrust_rates'")
        self.mode = mode
        self.params = params
        self.rate_loop = rate_loop or RateLoop(params)
        self.latest = np.zeros((0, 4))

    def reset(self, n_drones: int) -> None:
        """Motors off until the first action arrives; the rate loop starts at rest."""
        self.latest = np.zeros((n_drones, 4))
        self.rate_loop.reset(n_drones)

    def compute(self, meas: Measurement, ref: Reference, dt_s: float) -> np.ndarray:
        """U1 [N], U2..U4 [N m] per drone from the latest action, (N, 4)."""
        a = np.asarray(self.latest, dtype=float)
        if self.mode == "u":
            return a.copy()
        u = np.empty_like(a)
        u[:, 0] = a[:, 0]
        u[:, 1:] = self.rate_loop.moments(meas, a[:, 1:], dt_s)
        return u

    def attitude(self, meas: Measurement, rpy_d: np.ndarray, dt_s: float) -> np.ndarray:
        """U2..U4 [N m] for desired angles: a proportional angle loop (gain
        ``rate_loop.angle_gain_per_s``) commanding body rates to the rate loop."""
        err = wrap_angle(np.asarray(rpy_d, dtype=float) - meas.rpy_rad)
        return self.rate_loop.moments(meas, self.rate_loop.angle_gain_per_s * err, dt_s)


class RateLoop:
    """Body-rate controller with the rotor lag and the rotors' reaction torque in its design.

    Model per body axis k, linearised at hover: J_k dw/dt = M + beta_k (M_c - M), where M is
    the moment of the rotor thrusts and drag torques, which lags its command M_c with the rotor
    time constant tau (dM/dt = (M_c - M) / tau), and beta_k (M_c - M) is the reaction torque of
    the rotors' speed changes (``RotorInertia``: -Jr sum_i s_i dOmega_i/dt a_i). beta is 0 for
    roll and pitch (the rotor axes are vertical) and about 1.3 for the OS4's yaw. The law
    M_c = J a (w_c - w) - c M + w x (J w), with M read from the measured rotor speeds, gives
    tau s^2 + (1 + c + a beta tau) s + a = 0 for the rate: a = tau omega^2 and
    c = 2 zeta omega tau - 1 - a beta tau place both poles at bandwidth omega with damping zeta,
    with unit DC gain (a constant command is reached with no steady-state error when nothing
    else disturbs the axis). The reaction torque also puts a zero at s = -1 / (beta tau) in the
    command path (45 % overshoot on the OS4's yaw); the command is therefore prefiltered by
    1 / (beta tau s + 1), which cancels it, so every axis follows the same second-order response.

    Args:
        params: Vehicle parameters (inertia, rotor lag and inertia, geometry, thrust polynomial).
        bandwidth_radps: Closed-loop natural frequency omega, rad/s (> 0; well below the
            control rate's Nyquist frequency).
        damping: Closed-loop damping ratio zeta (> 0).
        rotor_inertia: The world models the rotors' reaction torque (``[physics]
            rotor_inertia``); without it beta = 0.
    """

    def __init__(self, params: VehicleParams, *, bandwidth_radps: float = 10.0,
                 damping: float = 0.7, rotor_inertia: bool = True) -> None:
        bandwidth_radps = validate.number("rate bandwidth_radps", bandwidth_radps, above=0.0)
        damping = validate.number("rate damping", damping, above=0.0)
        self.params = params
        self.mixer = Mixer(params)
        tau = params.motor_time_constant_s
        self.beta = reaction_gain(params, self.mixer) if rotor_inertia else np.zeros(3)
        self.a_per_s = tau * bandwidth_radps ** 2
        self.c = 2.0 * damping * bandwidth_radps * tau - 1.0 - self.a_per_s * self.beta * tau
        self.angle_gain_per_s = bandwidth_radps / (4.0 * damping)
        self.J = np.asarray(params.inertia_kgm2, dtype=float)
        self.prefilter_s = self.beta * tau  # time constant of the command prefilter, per axis
        self.w_f = np.zeros((0, 3))

    def reset(self, n_drones: int) -> None:
        """Starts the command prefilter at rest."""
        self.w_f = np.zeros((n_drones, 3))

    def moments(self, meas: Measurement, rates_radps: np.ndarray, dt_s: float) -> np.ndarray:
        """Moment commands U2..U4 [N m], (N, 3), for body-rate commands (N, 3) rad/s held
        over the next ``dt_s`` s."""
        w = meas.w_B
        if self.w_f.shape != w.shape:
            self.reset(w.shape[0])
        with np.errstate(divide="ignore", over="ignore"):
            k = np.where(self.prefilter_s > 0,
                         1.0 - np.exp(-dt_s / np.maximum(self.prefilter_s, 1e-300)), 1.0)
        self.w_f = self.w_f + k * (rates_radps - self.w_f)
        thrust = thrust_poly.evaluate(self.params.thrust_poly, meas.rotor_speed_rpm)
        m_now = self.mixer.u_from_thrust(thrust)[:, 1:]
        gyro = np.cross(w, w * self.J)
        return self.J * self.a_per_s * (self.w_f - w) - self.c * m_now + gyro


def reaction_gain(params: VehicleParams, mixer: Mixer) -> np.ndarray:
    """beta per body axis (3,): reaction torque of the rotors' speed changes per unit of the
    moment step (M_c - M) that causes them, linearised at hover.

    A moment step dU_k changes rotor i's thrust by inverse[i, k] dU_k, its speed by that over
    dT/dw at hover, at the rate (command - speed) / tau; the airframe feels -Jr s_i a_i times
    that rate (rad/s^2).
    """
    w_h = thrust_poly.invert(params.thrust_poly, params.hover_thrust_n)
    dT_dw = float(thrust_poly.slope(params.thrust_poly, w_h))  # N / RPM
    rpm_to_radps = 2.0 * np.pi / 60.0
    axis_spin = params.rotor_inertia_kgm2 * rpm_to_radps * params.spin[:, None] \
        * params.rotor_axis_B  # (4, 3) N m s per RPM
    per_unit = mixer.inverse[:, 1:] / dT_dw  # (4 rotors, 3 axes) RPM per N m
    return -np.einsum("ik,ik->k", axis_spin, per_unit) / params.motor_time_constant_s
