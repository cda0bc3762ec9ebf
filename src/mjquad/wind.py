"""Wind fields: the air velocity each drone's aerodynamics sees (it enters the body drag)."""

from __future__ import annotations

import numpy as np


class ConstantWind:
    """Steady wind ``speed_mps`` along ``direction`` (world frame)."""

    def __init__(self, speed_mps: float, direction: tuple[float, float, float]) -> None:
        d = np.asarray(direction, dtype=float)
        self.v_W = speed_mps * d / np.linalg.norm(d)

    def __call__(self, t_s: float, p_W: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.v_W, p_W.shape)


class GustWind:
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
