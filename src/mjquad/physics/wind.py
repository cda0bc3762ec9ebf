"""Wind fields: the air velocity each drone's aerodynamics sees (it enters the body drag)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


class WindField:
    """Role: the air velocity at each drone, world frame. The defaults are still air.

    A field with state (turbulence) draws from the generator given at :meth:`reset` and
    advances once per control step in :meth:`step`.
    """

    def reset(self, rng: np.random.Generator, n: int) -> None:
        """Starts an episode for ``n`` drones."""

    def step(self, dt_s: float, v_W: np.ndarray) -> None:
        """Advances the field by ``dt_s`` given the drones' velocities (N, 3) m/s."""

    def __call__(self, t_s: float, p_W: np.ndarray) -> np.ndarray:
        """Wind velocity at positions ``p_W`` (N, 3) m, (N, 3) m/s."""
        return np.zeros(np.shape(p_W))

    def gust_windows(self, t_end_s: float) -> list[tuple[float, float, float]]:
        """(start_s, end_s, sign) of each discrete gust starting before ``t_end_s``."""
        return []


class StillAir(WindField):
    """No wind."""


class ConstantWind(WindField):
    """Steady wind ``speed_mps`` along ``direction`` (world frame)."""

    def __init__(self, speed_mps: float, direction: tuple[float, float, float]) -> None:
        d = np.asarray(direction, dtype=float)
        self.v_W = speed_mps * d / np.linalg.norm(d)

    def __call__(self, t_s: float, p_W: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.v_W, p_W.shape)


class GustWind(WindField):
    """The seed's disturbance: gusts in two opposite directions, one every ``period_s``.

    Gust k (k = 0, 1, ...) starts at ``(k + 1) * period_s`` and lasts ``duration_s``; even gusts
    blow along ``direction``, odd gusts against it; the air is still in between.
    """

    def __init__(self, speed_mps: float, direction: tuple[float, float, float], *,
                 period_s: float, duration_s: float) -> None:
        if not 0 < duration_s <= period_s:
            raise ValueError(f"gust duration_s must be in (0, period_s], got {duration_s!r}")
        d = np.asarray(direction, dtype=float)
        self.v_W = speed_mps * d / np.linalg.norm(d)
        self.period_s = period_s
        self.duration_s = duration_s

    def sign(self, t_s: float) -> float:
        """+1, -1 during a gust, 0 between gusts."""
        k = int(np.floor(t_s / self.period_s)) - 1
        if k < 0 or t_s - (k + 1) * self.period_s >= self.duration_s:
            return 0.0
        return 1.0 if k % 2 == 0 else -1.0

    def gust_windows(self, t_end_s: float) -> list[tuple[float, float, float]]:
        """(start_s, end_s, sign) of each gust that starts before ``t_end_s``."""
        out = []
        k = 0
        while (k + 1) * self.period_s < t_end_s:
            start = (k + 1) * self.period_s
            out.append((start, start + self.duration_s, 1.0 if k % 2 == 0 else -1.0))
            k += 1
        return out

    def __call__(self, t_s: float, p_W: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.sign(t_s) * self.v_W, p_W.shape)


class DrydenTurbulence(WindField):
    """Mean wind plus Dryden turbulence (MIL-F-8785C low-altitude model), per drone.

    Intensities and scale lengths at height h (ft inside the standard's formulas, converted):
    sigma_w = 0.1 W20, sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4,
    L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2, with W20 the wind speed at 20 ft taken
    as ``speed_mps``. Each axis is the first-order (Gauss–Markov) form of its Dryden spectrum,
    x_{k+1} = (1 - V dt / L) x_k + sigma sqrt(2 V dt / L) eta_k (exact for u; the standard's
    v and w spectra are second order). V is the airspeed, at least 1 m/s. The gust components
    are along the mean wind (u), across it (v) and vertical (w); the state advances once per
    control step with the run's generator, so the same seed gives the same turbulence.
    """

    def __init__(self, speed_mps: float, direction: tuple[float, float, float], *,
                 altitude_m: float) -> None:
        d = np.asarray(direction, dtype=float)
        d = d / np.linalg.norm(d)
        self.mean_W = speed_mps * d
        h_ft = max(altitude_m, 1.0) / 0.3048
        self.sigma_w = 0.1 * speed_mps
        s = 0.177 + 0.000823 * h_ft
        self.sigma_uv = self.sigma_w / s**0.4
        self.L_m = np.array([h_ft / s**1.2, h_ft / s**1.2, h_ft]) * 0.3048
        horiz = np.array([d[0], d[1], 0.0])
        u = horiz / np.linalg.norm(horiz) if np.linalg.norm(horiz) > 1e-9 else np.array(
            [1.0, 0.0, 0.0])
        self.axes = np.stack([u, np.cross([0.0, 0.0, 1.0], u), [0.0, 0.0, 1.0]])  # u, v, w
        self.sigma = np.array([self.sigma_uv, self.sigma_uv, self.sigma_w])
        self.gust = np.zeros((1, 3))
        self.rng: np.random.Generator | None = None

    def reset(self, rng: np.random.Generator, n: int) -> None:
        """Draws each drone's initial gust from the stationary distribution."""
        self.rng = rng
        self.gust = self.sigma * rng.standard_normal((n, 3))  # stationary start

    def step(self, dt_s: float, v_W: np.ndarray) -> None:
        """Advances each drone's gust state by ``dt_s`` at its airspeed."""
        dt = dt_s
        airspeed = np.maximum(np.linalg.norm(v_W - self.mean_W, axis=1), 1.0)[:, None]
        a = np.clip(airspeed * dt / self.L_m, 0.0, 1.0)
        eta = self.rng.standard_normal(self.gust.shape)
        self.gust = (1.0 - a) * self.gust + self.sigma * np.sqrt(2.0 * a) * eta

    def __call__(self, t_s: float, p_W: np.ndarray) -> np.ndarray:
        return self.mean_W + self.gust @ self.axes


#: Wind kinds by name: (speed_mps, direction, period_s, duration_s, altitude_m) -> field.
WIND_KINDS: dict[str, Callable[..., WindField]] = {
    "none": lambda *, speed_mps, direction, period_s, duration_s, altitude_m: StillAir(),
    "constant": lambda *, speed_mps, direction, period_s, duration_s, altitude_m: ConstantWind(
        speed_mps, direction),
    "gusts": lambda *, speed_mps, direction, period_s, duration_s, altitude_m: GustWind(
        speed_mps, direction, period_s=period_s, duration_s=duration_s),
    "turbulence": lambda *, speed_mps, direction, period_s, duration_s, altitude_m:
        DrydenTurbulence(speed_mps, direction, altitude_m=altitude_m),
}
