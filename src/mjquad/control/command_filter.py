"""Second-order command filter: a smooth reference and its exact first two derivatives.

Command-filtered backstepping (Farrell, Polycarpou, Sharma and Dong, IEEE TAC 54(6), 2009):
the angle commands the position loop computes have no known derivatives, so each command c is
passed through the critically damped filter

    r_dd = wn^2 (c - r) - 2 wn r_d

and the attitude law tracks r, whose derivatives r_d and r_dd are the filter's own state (exact,
not estimated). The command is known at the control instants only; between two of them it is
taken to move linearly (first-order hold: c(t) = c_k + c_dot (t - t_k), c_dot =
(c_k+1 - c_k) / dt), under which the filter is solved exactly. In the coordinates
y = (r - c, r_d - c_dot) the filter reads y_dot = A y - (0, 2 wn c_dot), with
A = [[0, 1], [-wn^2, -2 wn]], so y moves towards y* = (-2 c_dot / wn, 0) as
y <- y* + Phi (y - y*), Phi = exp(A dt), whose closed form for the double pole -wn is

    Phi = e^(-wn dt) [[1 + wn dt, dt], [-wn^2 dt, 1 - wn dt]].

A ramp command is therefore followed at the steady lag 2 c_dot / wn with r_d = c_dot and
r_dd = 0 exactly (a zero-order hold would leave a saw-tooth in r_dd). A new command enters at
the call that delivers it. The step response 1 - (1 + wn t) e^(-wn t) does not overshoot, so a
stepped tilt command within its limit keeps r within it. For a sinusoidal command of frequency
w the tracking error is |1 - H(jw)| = |w (w - 2 j wn)| / |wn^2 - w^2 + 2 j wn w|, about
2 w / wn at low frequency. The first call after :meth:`CommandFilter.reset` starts at rest on
the command (r = c, r_d = 0), so a constant command gives r = c and zero derivatives exactly.
Angles are filtered on wrapped differences, so a heading command crossing +-pi does not make
the filter spin round.
"""

from __future__ import annotations

import numpy as np


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


class CommandFilter:
    """Per-drone, per-axis critically damped command filter (see the module docstring).

    Args:
        wn_radps: Natural frequency, rad/s, broadcastable to the commands' shape (N, k): a
            scalar, one per axis (k,), or one per drone and axis (N, k). 0 gives r = c with
            zero derivatives on that axis (no filter, no feed-forward).
        wrap: Filter on differences wrapped to [-pi, pi) (angles).

    Attributes:
        r, r_d, r_dd: The reference and its rates after the last call, (N, k), or None before
            the first.
    """

    def __init__(self, wn_radps: np.ndarray | float, *, wrap: bool = True) -> None:
        self.wn = np.asarray(wn_radps, dtype=float)
        if np.any(self.wn < 0) or not np.all(np.isfinite(self.wn)):
            raise ValueError(f"command filter frequency must be >= 0, got {self.wn.tolist()}")
        self.wrap = wrap
        self._off = self.wn == 0.0
        self._wn_safe = np.where(self._off, 1.0, self.wn)
        self._dt: float | None = None
        self.reset()

    def reset(self) -> None:
        """The next call starts at rest on its command."""
        self.r = self.r_d = self.r_dd = None
        self._c: np.ndarray | None = None

    @property
    def wn_safe(self) -> np.ndarray:
        """wn with 1 on the axes without a filter (the divisor of y*), rad/s."""
        return self._wn_safe

    @property
    def off(self) -> np.ndarray:
        """The axes without a filter (wn = 0), bool."""
        return self._off

    def state(self, n: int, k: int = 3) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray]:
        """The filter's state for a compiled step that advances it in place: (started, last
        command, r, r_d, r_dd), each (n, k); started is False (and the arrays are new) when
        the next call starts at rest on its command (after :meth:`reset`, or a new shape)."""
        if self._c is not None and self._c.shape == (n, k):
            return True, self._c, self.r, self.r_d, self.r_dd
        self._c, self.r, self.r_d, self.r_dd = (np.empty((n, k)) for _ in range(4))
        return False, self._c, self.r, self.r_d, self.r_dd

    def transition(self, dt_s: float) -> tuple[np.ndarray, ...]:
        """Phi = exp(A dt) over ``dt_s`` as (p00, p01, p10, p11) (cached for the last dt)."""
        return self._transition(dt_s)

    def _transition(self, dt_s: float) -> tuple[np.ndarray, ...]:
        if self._dt != dt_s:
            wn, dt = self.wn, dt_s
            e = np.exp(-wn * dt)
            self._phi = (e * (1 + wn * dt), e * dt, -e * wn**2 * dt, e * (1 - wn * dt))
            self._dt = dt_s
        return self._phi

    def __call__(self, c: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advances the filter by one control period ``dt_s`` to the new command ``c`` (N, k).

        Returns:
            (r, r_d, r_dd), each (N, k): the reference (rad, or the command's unit) and its
            first and second time derivatives (per s, per s^2).
        """
        c = np.array(c, dtype=float)
        if self._c is None or self._c.shape != c.shape:
            self._c = c
            self.r, self.r_d, self.r_dd = c.copy(), np.zeros_like(c), np.zeros_like(c)
            return self.r, self.r_d, self.r_dd
        dc = c - self._c
        d = self.r - self._c  # r - c at the start of the period
        if self.wrap:
            dc, d = _wrap(dc), _wrap(d)
        c_dot = dc / dt_s
        y1_star = -2.0 * c_dot / self._wn_safe
        p00, p01, p10, p11 = self._transition(dt_s)
        y1, y2 = d - y1_star, self.r_d - c_dot
        d_new = y1_star + p00 * y1 + p01 * y2
        self.r_d = c_dot + p10 * y1 + p11 * y2
        self.r = c + d_new
        self.r_dd = -self.wn**2 * d_new - 2.0 * self.wn * self.r_d
        self._c = c
        if self._off.any():  # axes without a filter: r = c, no derivatives
            self.r = np.where(self._off, c, self.r)
            self.r_d = np.where(self._off, 0.0, self.r_d)
            self.r_dd = np.where(self._off, 0.0, self.r_dd)
        return self.r, self.r_d, self.r_dd
