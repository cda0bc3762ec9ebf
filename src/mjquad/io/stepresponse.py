"""Step-response figures, used alike by tests, tuning, the metrics JSON and reports."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class StepMetrics:
    """Figures of a step response from y0 to the target r.

    Attributes:
        rise_time_s: Time from 10 % to 90 % of the step (None if 90 % is never reached).
        overshoot_pct: Peak excursion beyond r, in % of the step size (>= 0).
        settling_time_s: Time after the step start from which |y - r| stays within 2 % of the
            step size (None if it never settles).
        steady_state_error_m: Mean of r - y over the last 10 % of the window.
        mse: Mean squared error between r and y over the window.
    """

    rise_time_s: float | None
    overshoot_pct: float
    settling_time_s: float | None
    steady_state_error_m: float
    mse: float

    def as_dict(self) -> dict:
        return asdict(self)


def step_metrics(t_s: np.ndarray, y: np.ndarray, target: float, *, y0: float | None = None,
                 band: float = 0.02) -> StepMetrics:
    """Step-response figures of samples ``y`` at times ``t_s`` (step applied at ``t_s[0]``).

    Args:
        t_s: Sample times, (T,), s.
        y: Response, (T,).
        target: Step target r.
        y0: Initial value; defaults to ``y[0]``.
        band: Settling band as a fraction of the step size.
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    y0 = float(y[0]) if y0 is None else float(y0)
    step = target - y0
    if abs(step) < 1e-12:
        raise ValueError("step size is zero")
    frac = (y - y0) / step
    i10 = np.flatnonzero(frac >= 0.1)
    i90 = np.flatnonzero(frac >= 0.9)
    rise = float(t[i90[0]] - t[i10[0]]) if i90.size and i10.size else None
    overshoot = float(max(0.0, (frac.max() - 1.0) * 100.0))
    outside = np.flatnonzero(np.abs(y - target) > band * abs(step))
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == y.size - 1:
        settling = None
    else:
        settling = float(t[outside[-1] + 1] - t[0])
    tail = max(1, y.size // 10)
    sse = float(np.mean(target - y[-tail:]))
    return StepMetrics(rise, overshoot, settling, sse, float(np.mean((target - y) ** 2)))
