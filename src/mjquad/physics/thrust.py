"""Thrust–RPM polynomial of one rotor: fit from measured data, evaluate, invert.

The model is ``T(w) = c2 * w**2 + c3 * w**3`` with ``w`` the rotor speed [RPM] and ``T`` the
static thrust [N]. It is fitted to the seed paper's Table 2 by least squares with the coefficients
constrained to be non-negative, in two weightings: absolute residuals (every newton counts the
same, which favours the large thrusts at the top of the table) and relative residuals (each row
weighted by 1/T, every percent counts the same). :func:`choose` keeps the one with the smaller
largest relative error over the *flown range*, the table rows within a factor
:data:`FLOWN_THRUST_FACTOR` of the hover thrust: on Table 2 the absolute fit is off by +11 % at
2790 RPM, next to hover, the relative fit by at most 5.9 % over the whole table.

The form is physical down to zero speed: ``T(0) = 0``,
``dT/dw(0) = 0`` (momentum theory's quadratic law at low speed) and ``T`` is non-negative and
strictly increasing for ``w > 0``, so it can be inverted uniquely. The unconstrained quadratic
``a w^2 + b w + c`` fits Table 2 slightly better (RMS 0.15 N against 0.17 N) but gives
``T(0) = 0.05 N`` and is not monotone (it dips to 0.008 N at 408 RPM); the through-origin
``a w^2 + b w`` is negative below 733 RPM.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import nnls

from mjquad import validate

#: Powers of the rotor speed in the polynomial.
POWERS: tuple[int, ...] = (2, 3)

#: Weightings of the least-squares residual :func:`fit` offers.
WEIGHTINGS: tuple[str, ...] = ("relative", "absolute")

#: The flown range is hover thrust / k ... hover thrust * k: k = 2 spans a vertical
#: acceleration of -g/2 to +g, the envelope of the take-off and the formation manoeuvres.
FLOWN_THRUST_FACTOR = 2.0


@dataclass(frozen=True)
class ThrustTable:
    """Measured thrust of one rotor.

    Attributes:
        speed_rpm: Rotor speeds, shape (K,), RPM, strictly increasing.
        thrust_n: Measured thrust at each speed, shape (K,), N.
        source: Where the numbers come from (file path).
    """

    speed_rpm: np.ndarray
    thrust_n: np.ndarray
    source: str


@dataclass(frozen=True)
class ThrustFit:
    """Result of fitting the thrust polynomial.

    Attributes:
        coefficients: ``(c0, c1, c2, c3)`` in N / RPM**k; c0 = c1 = 0 by construction.
        rms_residual_n: Root-mean-square residual over the table, N.
        max_residual_n: Largest absolute residual over the table, N.
        max_relative_error: Largest |fit - measured| / measured over the table.
        weighting: ``"relative"`` or ``"absolute"`` (see :data:`WEIGHTINGS`).
    """

    coefficients: tuple[float, float, float, float]
    rms_residual_n: float
    max_residual_n: float
    max_relative_error: float
    weighting: str = "relative"

    def relative_error(self, table: ThrustTable) -> np.ndarray:
        """(fit - measured) / measured at every row of ``table``, shape (K,)."""
        return evaluate(np.asarray(self.coefficients), table.speed_rpm) / table.thrust_n - 1.0


def load_table(path: str | Path) -> ThrustTable:
    """Reads a ``rpm,thrust_n`` CSV (``#`` comment lines allowed).

    Raises:
        ValueError: on a missing column, a non-numeric value or non-increasing speeds, naming the
            file, line and value.
    """
    path = Path(path)
    text = validate.text_file(path, what="CSV file")
    rows = [line for line in text.splitlines() if line and not line.startswith("#")]
    reader = csv.DictReader(rows)
    if reader.fieldnames is None or {"rpm", "thrust_n"} - set(reader.fieldnames):
        raise ValueError(f"{path}: header must name columns 'rpm,thrust_n', "
                         f"got {reader.fieldnames}")
    speed, thrust = [], []
    for lineno, row in enumerate(reader, start=2):
        try:
            speed.append(float(row["rpm"]))
            thrust.append(float(row["thrust_n"]))
        except (TypeError, ValueError):
            raise ValueError(f"{path}: data row {lineno}: not a number: {row!r}") from None
    speed_rpm, thrust_n = np.asarray(speed), np.asarray(thrust)
    if speed_rpm.size < len(POWERS) or np.any(np.diff(speed_rpm) <= 0):
        raise ValueError(f"{path}: need >= {len(POWERS)} rows with strictly increasing rpm")
    return ThrustTable(speed_rpm, thrust_n, str(path))


def fit(table: ThrustTable, weighting: str = "relative") -> ThrustFit:
    """Non-negative least squares fit of ``c2 w^2 + c3 w^3`` to the table.

    Args:
        table: The measurements.
        weighting: ``"absolute"`` minimises sum (T_fit - T)^2; ``"relative"`` minimises
            sum ((T_fit - T) / T)^2.

    Raises:
        ValueError: on an unknown weighting, or a relative fit to a non-positive thrust.
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting = {weighting!r}: expected one of {WEIGHTINGS}")
    if weighting == "relative" and np.any(table.thrust_n <= 0.0):
        k = int(np.flatnonzero(table.thrust_n <= 0.0)[0])
        raise ValueError(f"{table.source}: thrust_n = {table.thrust_n[k]:g} at rpm = "
                         f"{table.speed_rpm[k]:g}: a relative fit needs every thrust_n > 0")
    scale = 1e3  # columns in (w / 1000 RPM)**k keep the problem well conditioned
    weight = 1.0 / table.thrust_n if weighting == "relative" else np.ones_like(table.thrust_n)
    basis = np.stack([(table.speed_rpm / scale) ** k for k in POWERS], axis=1)
    scaled, _ = nnls(basis * weight[:, None], table.thrust_n * weight)
    coeffs = [0.0, 0.0, 0.0, 0.0]
    for k, c in zip(POWERS, scaled, strict=True):
        coeffs[k] = float(c / scale**k)
    residual = evaluate(np.asarray(coeffs), table.speed_rpm) - table.thrust_n
    return ThrustFit(
        coefficients=tuple(coeffs),  # type: ignore[arg-type]
        rms_residual_n=float(np.sqrt(np.mean(residual**2))),
        max_residual_n=float(np.max(np.abs(residual))),
        max_relative_error=float(np.max(np.abs(residual / table.thrust_n))),
        weighting=weighting,
    )


def flown_rows(table: ThrustTable, hover_thrust_n: float) -> np.ndarray:
    """Indices of the rows in the flown range, hover / k <= T <= hover * k, plus the two rows
    that bracket the hover thrust (so the range is never empty)."""
    k = FLOWN_THRUST_FACTOR
    inside = (table.thrust_n >= hover_thrust_n / k) & (table.thrust_n <= hover_thrust_n * k)
    above = int(np.searchsorted(table.thrust_n, hover_thrust_n))
    inside[max(above - 1, 0):above + 1] = True
    return np.flatnonzero(inside)


def flown_error(f: ThrustFit, table: ThrustTable, hover_thrust_n: float) -> float:
    """Largest relative error of ``f`` over the flown range."""
    return float(np.max(np.abs(f.relative_error(table)[flown_rows(table, hover_thrust_n)])))


def choose(table: ThrustTable, hover_thrust_n: float) -> tuple[ThrustFit, list[ThrustFit]]:
    """Fits every weighting; returns the one with the smallest flown-range relative error and
    all the fits (in :data:`WEIGHTINGS` order)."""
    fits = [fit(table, w) for w in WEIGHTINGS]
    return min(fits, key=lambda f: flown_error(f, table, hover_thrust_n)), fits


def interpolated_speed_rpm(table: ThrustTable, thrust_n: float) -> float:
    """Speed at ``thrust_n`` interpolated linearly between the table's rows, RPM."""
    return float(np.interp(thrust_n, table.thrust_n, table.speed_rpm))


def evaluate(coefficients: np.ndarray, speed_rpm: np.ndarray) -> np.ndarray:
    """Thrust [N] at rotor speed ``speed_rpm`` [RPM], any shape (Horner's rule)."""
    c0, c1, c2, c3 = coefficients
    w = np.asarray(speed_rpm, dtype=float)
    if c0 == 0.0 and c1 == 0.0:
        return w * w * (c3 * w + c2)
    return ((c3 * w + c2) * w + c1) * w + c0


def slope(coefficients: np.ndarray, speed_rpm: np.ndarray) -> np.ndarray:
    """dT/dw [N/RPM] at ``speed_rpm``."""
    _, c1, c2, c3 = coefficients
    w = np.asarray(speed_rpm, dtype=float)
    return (3.0 * c3 * w + 2.0 * c2) * w + c1


def invert(coefficients: np.ndarray, thrust_n: np.ndarray, *, iterations: int = 6) -> np.ndarray:
    """Rotor speed [RPM] that gives ``thrust_n`` [N] (non-negative), vectorised.

    Newton's method started from the quadratic term's exact inverse; the polynomial is convex and
    increasing for w > 0, so the iteration converges monotonically. Six iterations reach machine
    precision over the measured range (checked in the tests). :class:`Inverse` is the fast
    table-based equivalent used inside the control loop.

    Args:
        coefficients: ``(c0, c1, c2, c3)`` with c0 = c1 = 0 and c2 > 0, c3 >= 0.
        thrust_n: Desired thrust, any shape, N; negative values are treated as 0.
        iterations: Newton iterations.
    """
    c2 = coefficients[2]
    t = np.maximum(np.asarray(thrust_n, dtype=float), 0.0)
    w = np.sqrt(t / c2)  # upper bound: c3 >= 0 makes the true root smaller
    for _ in range(iterations):
        d = slope(coefficients, w)
        w = np.where(d > 0.0, w - (evaluate(coefficients, w) - t) / np.where(d > 0, d, 1.0), 0.0)
    return np.maximum(w, 0.0)


class Inverse:
    """Fast inverse of the polynomial on ``[0, w_max]``: a lookup table plus one Newton step.

    Linear interpolation in a 2049-point table of speed against sqrt(thrust) is accurate to
    about 1e-3 RPM; one Newton step from there reaches 1e-6 RPM (quadratic convergence, checked
    in the tests). Thrusts above T(w_max) map to w_max.
    """

    def __init__(self, coefficients: np.ndarray, w_max_rpm: float, points: int = 2049) -> None:
        self.c = np.asarray(coefficients, dtype=float)
        w = np.linspace(0.0, w_max_rpm, points)
        # Tabulated against sqrt(T): w(sqrt T) is nearly linear (exactly so for a pure
        # quadratic), so linear interpolation is accurate from zero speed up.
        self.s_grid = np.sqrt(evaluate(self.c, w))
        self.w_grid = w
        self.w_max = float(w_max_rpm)

    def __call__(self, thrust_n: np.ndarray) -> np.ndarray:
        t = np.maximum(thrust_n, 0.0)
        w = np.interp(np.sqrt(t), self.s_grid, self.w_grid)
        d = slope(self.c, w)
        w -= np.divide(evaluate(self.c, w) - t, d, out=np.zeros_like(w), where=d > 0)
        return np.minimum(w, self.w_max)
