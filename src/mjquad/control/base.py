"""What every controller consumes and produces."""

from __future__ import annotations

import abc
import dataclasses

import numpy as np

from mjquad.control import kernel as control_kernel
from mjquad.physics import compiled as compiled_kernels
from mjquad.physics.vehicle import VehicleParams
from mjquad.state import Measurement, Reference


class Controller(abc.ABC):
    """Role: a decentralised controller; row i of every output depends on row i of the inputs.

    Attributes:
        name: Registry name (``"pid"``, ``"backstepping"``).
        params: Vehicle parameters the law was built for.
    """

    name: str
    params: VehicleParams

    @abc.abstractmethod
    def reset(self, n_drones: int) -> None:
        """Clears integrators and filters for a team of ``n_drones``."""

    @abc.abstractmethod
    def compute(self, meas: Measurement, ref: Reference, dt_s: float) -> np.ndarray:
        """U1 [N], U2..U4 [N m] per drone, shape (N, 4)."""

    @abc.abstractmethod
    def attitude(self, meas: Measurement, rpy_d: np.ndarray, dt_s: float) -> np.ndarray:
        """The attitude law alone: U2..U4 [N m] for desired angles ``rpy_d`` (N, 3) rad."""


def desired_attitude(
    a_W: np.ndarray, yaw_rad: np.ndarray, params: VehicleParams, *, max_tilt_rad: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertical force and roll/pitch that produce the desired acceleration (model.md 4.2).

    Exact inversion of x_dd = ux U1/m, y_dd = uy U1/m, z_dd = -g + c(phi)c(theta) U1/m for the
    thrust direction, with the tilt limited to ``max_tilt_rad``. The controllers then divide
    the vertical force by c(phi)c(theta) of the *measured* attitude (SEED eq 71).

    Args:
        a_W: Desired accelerations, (N, 3), m/s^2.
        yaw_rad: Heading, (N,), rad.
        params: Vehicle parameters (mass, g).
        max_tilt_rad: Limit on |phi_d| and |theta_d|.

    Returns:
        (f_z (N,) vertical force in N, phi_d (N,), theta_d (N,) in rad).
    """
    m, g = params.mass_kg, params.gravity_mps2
    f = m * a_W
    f[:, 2] = np.maximum(f[:, 2] + m * g, 0.1 * m * g)  # never ask for downward thrust
    u1 = np.sqrt(np.einsum("ni,ni->n", f, f))
    ux, uy = f[:, 0] / u1, f[:, 1] / u1
    s, c = np.sin(yaw_rad), np.cos(yaw_rad)
    phi = np.arcsin(clip(ux * s - uy * c, 1.0))
    theta = np.arcsin(clip((ux * c + uy * s) / np.cos(phi), 1.0))
    return f[:, 2], clip(phi, max_tilt_rad), clip(theta, max_tilt_rad)


def clip(x: np.ndarray, limit: float) -> np.ndarray:
    """x limited to [-limit, limit] (two ufunc calls; np.clip's wrapper costs more)."""
    return np.minimum(np.maximum(x, -limit), limit)


def collective_thrust(f_z: np.ndarray, rpy_rad: np.ndarray, *, min_cos: float = 0.5) -> np.ndarray:
    """U1 = f_z / (cos(phi) cos(theta)) with the measured attitude (SEED eq 71), (N,) N."""
    c = np.maximum(np.cos(rpy_rad[:, 0]) * np.cos(rpy_rad[:, 1]), min_cos)
    return f_z / c


def gain_rows(gains, cls: type, same: str) -> list:
    """One gain set, or one per drone, as a list; the ``same`` field must agree across rows.

    Raises:
        ValueError: if the rows disagree on ``same`` (e.g. the PID reading).
    """
    if isinstance(gains, cls):
        return [gains]
    if isinstance(gains, str | bytes) or not hasattr(gains, "__iter__"):
        raise TypeError(f"gains must be a {cls.__name__} or a sequence of them (one per "
                        f"drone), got {type(gains).__name__} {gains!r:.60}")
    rows = list(gains)
    wrong = [type(g).__name__ for g in rows if not isinstance(g, cls)]
    if wrong or not rows:
        raise TypeError(f"gains must be {cls.__name__} rows, got "
                        f"{wrong or 'an empty sequence'}")
    if len({getattr(g, same) for g in rows}) != 1:
        raise ValueError(f"batched {cls.__name__} rows must share one {same}")
    return rows


def check_numbers(gains, who: str) -> None:
    """Every numeric field of a gain set (a number or a tuple of numbers) is finite.

    Raises:
        ValueError: naming ``who``, the field and its value (NaN would pass every range
            check that follows: all its comparisons are false).
    """
    for f in dataclasses.fields(gains):
        v = getattr(gains, f.name)
        if f.type in (str, "str"):
            continue  # (a reading or variant name, checked by the caller)
        values = (v.ravel().tolist() if isinstance(v, np.ndarray) else
                  v if isinstance(v, tuple | list) else (v,))
        if not all(isinstance(x, int | float | np.integer | np.floating)
                   and not isinstance(x, bool) and np.isfinite(x) for x in values):
            raise ValueError(f"{who} {f.name} must be finite numbers, got {v!r}")


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


class CompiledLaw:
    """Plumbing shared by the controllers' compiled path (:mod:`mjquad.control.kernel`).

    Attributes:
        compiled: :meth:`Controller.compute` runs the kernels (False: the numpy reference).
        kernel_load_s: Seconds the construction spent compiling or loading the kernels (0
            when already loaded in this process).
    """

    params: VehicleParams
    gain_table: np.ndarray

    def setup_compiled(self, compiled: bool) -> None:
        """Loads (or compiles) the kernels now, so that the stepping loop never does."""
        self.compiled = bool(compiled)
        self.kernel_load_s = compiled_kernels.warm_up() if self.compiled else 0.0
        m, g = self.params.mass_kg, self.params.gravity_mps2
        self.mass_terms = (float(m), m * g, 0.1 * m * g)  # m, m g, the least vertical force
        self._buffers: tuple[np.ndarray, ...] = ()

    def fits(self, meas, ref, state: np.ndarray) -> bool:
        """The kernels can take these inputs: (N, 3) / (N,) arrays over one team of N, the
        controller's state and gains sized for it (else :meth:`compute` runs the numpy path,
        which broadcasts or raises as numpy does)."""
        try:
            n = meas.p_W.shape[0]
            s3 = (n, 3)
            return (meas.p_W.shape == s3 and meas.v_W.shape == s3 and meas.rpy_rad.shape == s3
                    and meas.rpy_rate_radps.shape == s3 and ref.p_W.shape == s3
                    and ref.v_W.shape == s3 and ref.a_W.shape == s3
                    and ref.yaw_rad.shape == (n,) and state.shape == s3
                    and self.gain_table.shape[0] in (1, n))
        except AttributeError:
            return False

    def buffers(self, n: int, width: int) -> tuple[np.ndarray, ...]:
        """Work arrays of the kernels for a team of n: scratch (n, width), sin(phi_d), phi_d,
        sin(theta_d), theta_d (n,) each (re-used from call to call)."""
        b = self._buffers
        if not b or b[0].shape != (n, width):
            b = self._buffers = (np.empty((n, width)),) + tuple(np.empty(n) for _ in range(4))
        return b

    @staticmethod
    def tilt_angles(bufs: tuple[np.ndarray, ...]) -> None:
        """phi_d = arcsin(sin_phi), then theta_d from it, with numpy's arcsin (bit for bit
        the reference's) on the team's arrays."""
        scratch, s_phi, phi, s_theta, theta = bufs
        np.arcsin(s_phi, out=phi)
        control_kernel.tilt_theta_arg(phi, scratch, s_theta)
        np.arcsin(s_theta, out=theta)


def as_float(meas, ref):
    """(meas, ref) with every array field converted to float64 (for the kernels)."""
    conv = {f.name: np.asarray(getattr(meas, f.name), float) for f in dataclasses.fields(meas)
            if getattr(meas, f.name) is not None}
    return (dataclasses.replace(meas, **conv),
            dataclasses.replace(ref, **{f.name: np.asarray(getattr(ref, f.name), float)
                                        for f in dataclasses.fields(ref)}))
