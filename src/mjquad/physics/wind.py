"""Wind fields: the air velocity each drone's aerodynamics sees (it enters the body drag).

Dryden turbulence lives in :mod:`mjquad.physics.turbulence`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mjquad import validate


class WindField:
    """Role: the air velocity at each drone, world frame. The defaults are still air.

    A field with state (turbulence) draws from the generator given at :meth:`reset` and
    advances once per control step in :meth:`step`; a frozen field (Dryden turbulence,
    :mod:`mjquad.physics.turbulence`) is a function of time and position and may draw, in a
    deterministic order, when :meth:`__call__` reaches air it has not generated yet.
    """

    def reset(self, rng: np.random.Generator, n: int) -> None:
        """Starts an episode for ``n`` drones."""

    def step(self, dt_s: float, v_W: np.ndarray) -> None:
        """Advances the field by ``dt_s`` given the drones' velocities (N, 3) m/s."""

    def __call__(self, t_s: float, p_W: np.ndarray) -> np.ndarray:
        """Wind velocity at positions ``p_W`` (N, 3) m, (N, 3) m/s."""
        return np.zeros(np.shape(p_W))

    @property
    def still(self) -> bool:
        """The air is still everywhere, always: the field keeps this class's own (zero)
        :meth:`__call__`, so a caller may pass zeros instead of calling it."""
        return type(self).__call__ is WindField.__call__

    def gust_windows(self, t_end_s: float) -> list[tuple[float, float, float]]:
        """(start_s, end_s, sign) of each discrete gust starting before ``t_end_s``."""
        return []


class StillAir(WindField):
    """No wind."""


def wind_velocity(speed_mps: float, direction) -> np.ndarray:
    """``speed_mps`` (finite, >= 0) along the unit vector of ``direction`` (three finite
    numbers, not all zero), (3,) m/s; a ValueError names the bad argument."""
    speed = validate.number("wind speed_mps", speed_mps, lo=0.0)
    d = validate.vector("wind direction", direction, 3, nonzero=True)
    norm = np.linalg.norm(d)
    if not norm > 0 or not np.isfinite(speed * d / norm).all():
        raise ValueError(f"wind direction {direction!r} is too short to give a direction")
    return speed * d / norm


class ConstantWind(WindField):
    """Steady wind ``speed_mps`` along ``direction`` (world frame)."""

    def __init__(self, speed_mps: float, direction: tuple[float, float, float]) -> None:
        self.v_W = wind_velocity(speed_mps, direction)

    def __call__(self, t_s: float, p_W: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.v_W, p_W.shape)


class GustWind(WindField):
    """The seed's disturbance: gusts in two opposite directions, one every ``period_s``.

    Gust k (k = 0, 1, ...) starts at ``(k + 1) * period_s`` and lasts ``duration_s``; even gusts
    blow along ``direction``, odd gusts against it; the air is still in between.
    """

    def __init__(self, speed_mps: float, direction: tuple[float, float, float], *,
                 period_s: float, duration_s: float) -> None:
        period_s = validate.number("gust period_s", period_s, above=0.0)
        if not (validate.number("gust duration_s", duration_s, above=0.0) <= period_s):
            raise ValueError(f"gust duration_s must be in (0, period_s], got {duration_s!r}")
        self.v_W = wind_velocity(speed_mps, direction)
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


def _dryden(*, speed_mps: float, direction: tuple[float, float, float], height_m: float,
            intensity: str = "speed", sigma_mps: tuple[float, float, float] = (0.0, 0.0, 0.0),
            control_dt_s: float = 0.01, **_: object) -> WindField:
    """Dryden turbulence (:mod:`mjquad.physics.turbulence`, which builds on this module)."""
    from mjquad.physics.turbulence import W20_MPS, DrydenTurbulence

    return DrydenTurbulence(speed_mps, direction, height_m=height_m,
                            w20_mps=None if intensity == "speed" else W20_MPS[intensity],
                            sigma_mps=sigma_mps, control_dt_s=control_dt_s)


#: Wind kinds by name: keyword arguments (the ``[wind]`` keys, ``height_m`` of the turbulence
#: scales and the ``control_dt_s``; each kind takes the ones it needs) -> field.
WIND_KINDS: dict[str, Callable[..., WindField]] = {
    "none": lambda **_: StillAir(),
    "constant": lambda *, speed_mps, direction, **_: ConstantWind(speed_mps, direction),
    "gusts": lambda *, speed_mps, direction, period_s, duration_s, **_: GustWind(
        speed_mps, direction, period_s=period_s, duration_s=duration_s),
    "turbulence": _dryden,
}
