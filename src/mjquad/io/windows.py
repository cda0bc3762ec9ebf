"""Streaming figures over time windows: the altitude step response and the gust responses.

Both are fed blocks of samples in time order and give, at the end, exactly the figures that
:func:`mjquad.io.stepresponse.step_metrics` and the batch gust analysis give on the whole
series: first crossing times, maxima and "last time outside the band" are tracked sample by
sample; means are running sums.
"""

from __future__ import annotations

import math

import numpy as np

#: Settling band (fraction of the step) and gust recovery band (m).
STEP_BAND, GUST_BAND_M = 0.02, 0.05
#: Samples after a gust's end within which its peak deviation is taken, s.
GUST_PEAK_AFTER_S = 5.0


def _last_true(mask: np.ndarray) -> np.ndarray:
    """Index of the last True row of each column of a (k, N) mask, -1 where none."""
    k = len(mask)
    last = k - 1 - np.argmax(mask[::-1], axis=0)
    return np.where(mask.any(axis=0), last, -1)


class _LastExit:
    """Per drone: the time of the sample after the last one outside a band (streamed)."""

    def __init__(self, n: int, outside_at_start: np.ndarray | bool = False) -> None:
        self.seen = False
        self.ever_out = np.broadcast_to(outside_at_start, (n,)).copy()
        self.pending = self.ever_out.copy()  # the latest sample was outside
        self.follow_t = np.full(n, np.nan)

    def update(self, t: np.ndarray, outside: np.ndarray) -> np.ndarray:
        """Feeds samples t (m,) with outside (m, N); returns the last outside row, -1: none."""
        m = len(t)
        if m == 0:
            return np.full(len(self.pending), -1)
        self.seen = True
        last = _last_true(outside)
        hit = last >= 0
        nxt = t[np.minimum(last + 1, m - 1)]
        self.follow_t = np.where(hit & (last < m - 1), nxt, self.follow_t)
        self.follow_t = np.where(~hit & self.pending, t[0], self.follow_t)
        self.pending = np.where(hit, last == m - 1, False)
        self.ever_out |= hit
        return last

    def time(self, i: int, since: float) -> float | None:
        """0 if never outside, None if the last sample is outside, else follow_t - since."""
        if not self.ever_out[i]:
            return 0.0
        if self.pending[i]:
            return None
        return float(self.follow_t[i] - since)


class StepWindow:
    """Altitude step response of every drone over the samples before ``t_end_s``.

    The series is the initial altitude at t = 0 followed by the window's samples, as in the
    batch metrics.

    Args:
        y0: Initial altitude of each drone, (N,) m.
        t_end_s: End of the window (exclusive), s (inf: the whole run).
    """

    def __init__(self, y0: np.ndarray, t_end_s: float) -> None:
        self.y0 = np.asarray(y0, dtype=float)
        self.t_end_s = float(t_end_s)
        self.n_win = 0
        n = len(self.y0)
        self.t10, self.t90 = np.full(n, np.nan), np.full(n, np.nan)
        self.max_frac = np.zeros(n)  # the initial point's fraction is 0
        self.noise_n, self.noise_mean, self.noise_m2 = np.zeros(n), np.zeros(n), np.zeros(n)
        self.tail: list[tuple[int, np.ndarray]] = []
        self.target = self.step = self.exit = None

    def start(self, target: np.ndarray) -> None:
        """Sets the step target (the first sample's altitude reference), (N,) m."""
        self.target = np.asarray(target, dtype=float).copy()
        self.step = self.target - self.y0
        self.band = STEP_BAND * np.abs(self.step)
        self.exit = _LastExit(len(self.y0), np.abs(self.y0 - self.target) > self.band)

    def update(self, t: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Feeds a block t (k,), z (k, N); returns each drone's last row in the block outside
        the settling band (-1: none), over the window's rows (a prefix of the block)."""
        kw = int(np.count_nonzero(t < self.t_end_s))
        if kw == 0:
            return np.full(len(self.y0), -1)
        tw, zw = t[:kw], z[:kw]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = (zw - self.y0) / self.step
        for thr, first in ((0.1, self.t10), (0.9, self.t90)):
            hit = frac >= thr
            new = np.isnan(first) & hit.any(axis=0)
            first[new] = tw[np.argmax(hit, axis=0)[new]]
        self.max_frac = np.maximum(self.max_frac, frac.max(axis=0))
        last = self.exit.update(tw, np.abs(zw - self.target) > self.band)
        # Noise: statistics of the samples after the last one outside the band (Chan merge).
        keep = np.arange(kw)[:, None] > last[None]
        cnt = keep.sum(axis=0).astype(float)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(cnt > 0, np.where(keep, zw, 0.0).sum(axis=0) / cnt, 0.0)
        m2 = np.where(keep, (zw - mean) ** 2, 0.0).sum(axis=0)
        reset = last >= 0
        n_a = np.where(reset, 0.0, self.noise_n)
        tot = n_a + cnt
        with np.errstate(invalid="ignore", divide="ignore"):
            delta = mean - self.noise_mean
            self.noise_mean = np.where(tot > 0, (n_a * self.noise_mean + cnt * mean) / tot, 0.0)
            self.noise_m2 = np.where(reset, 0.0, self.noise_m2) + m2 + np.where(
                tot > 0, delta ** 2 * n_a * cnt / tot, 0.0)
        self.noise_n = tot
        self.tail.append((self.n_win, zw.copy()))
        self.n_win += kw
        start = self.n_win - max(1, (self.n_win + 1) // 10)  # first window row of the tail
        while self.tail and self.tail[0][0] + len(self.tail[0][1]) <= start:
            self.tail.pop(0)
        return last

    def finish(self) -> list[dict]:
        """Rise time, overshoot, settling time, steady-state error and noise of each drone
        (None each when the window holds 2 samples or fewer)."""
        out = []
        y = np.concatenate([b for _, b in self.tail]) if self.tail else None
        for i in range(len(self.y0)):
            a = dict(rise_time_s=None, overshoot_pct=None, settling_time_s=None,
                     steady_state_error_m=None, noise_std_m=None)
            if self.n_win > 2 and abs(self.step[i]) >= 1e-12:
                if not (np.isnan(self.t10[i]) or np.isnan(self.t90[i])):
                    a["rise_time_s"] = float(self.t90[i] - self.t10[i])
                a["overshoot_pct"] = float(max(0.0, (self.max_frac[i] - 1.0) * 100.0))
                a["settling_time_s"] = self.exit.time(i, 0.0)
                tail = max(1, (self.n_win + 1) // 10)
                a["steady_state_error_m"] = float(np.mean(self.target[i] - y[-tail:, i]))
                if a["settling_time_s"] is not None and self.noise_n[i] > 2:
                    a["noise_std_m"] = float(np.sqrt(self.noise_m2[i] / self.noise_n[i]))
            out.append(a)
        return out


class _Gust:
    """Running figures of one gust window for every drone."""

    def __init__(self, start: float, end: float, sign: float, nxt: float, n: int) -> None:
        self.start, self.end, self.sign, self.nxt = start, end, sign, nxt
        self.b_sum, self.b_n = np.zeros(n), 0
        self.d_sq, self.d_n = np.zeros(n), 0
        # Two variants: the next gust counted (bounded) or not (it never completed).
        self.peak = [np.full(n, -np.inf), np.full(n, -np.inf)]
        self.rec = [_LastExit(n), _LastExit(n)]

    def update(self, t: np.ndarray, err: np.ndarray) -> None:
        s, e = self.start, self.end
        before = (t >= s - 1.0) & (t < s)
        if before.any():
            self.b_sum = self.b_sum + err[before].sum(axis=0)
            self.b_n += int(before.sum())
        during = (t >= s) & (t < e)
        if during.any():
            self.d_sq = self.d_sq + (err[during] ** 2).sum(axis=0)
            self.d_n += int(during.sum())
        level = self.b_sum / self.b_n if self.b_n else np.zeros_like(self.b_sum)
        for v, stop in enumerate((self.nxt, math.inf)):
            win = (t >= s) & (t < min(stop, e + GUST_PEAK_AFTER_S))
            if win.any():
                self.peak[v] = np.maximum(self.peak[v], err[win].max(axis=0))
            after = (t >= e) & (t < stop)
            if after.any():
                with np.errstate(invalid="ignore"):
                    self.rec[v].update(t[after], err[after] > level + GUST_BAND_M)

    def figures(self, i: int, bounded: bool) -> dict:
        v = 0 if bounded else 1
        return {"start_s": float(self.start), "end_s": float(self.end), "sign": float(self.sign),
                "rms_deviation_m": float(np.sqrt(self.d_sq[i] / self.d_n)),
                "peak_deviation_m": float(self.peak[v][i]),
                "recovery_time_s": self.rec[v].time(i, self.end) if self.rec[v].seen else None}


class GustWindows:
    """Deviation during each discrete gust and recovery after it, for every drone.

    Args:
        planned: (start_s, end_s, sign) of every gust the run may see, in time order.
        n: Team size N.
    """

    def __init__(self, planned: tuple[tuple[float, float, float], ...], n: int) -> None:
        self.planned = tuple(tuple(map(float, w)) for w in planned)
        self.n = n
        self.gusts: list[_Gust] = []
        self.first_live = 0  # gusts before this one need no more samples

    def update(self, t: np.ndarray, err: np.ndarray) -> None:
        """Feeds a block t (k,), err (k, N) (distance from the reference; NaN where inactive)."""
        if len(t) == 0:
            return
        while len(self.gusts) < len(self.planned) and \
                self.planned[len(self.gusts)][0] - 1.0 <= t[-1]:
            k = len(self.gusts)
            s, e, sign = self.planned[k]
            nxt = self.planned[k + 1][0] if k + 1 < len(self.planned) else math.inf
            self.gusts.append(_Gust(s, e, sign, nxt, self.n))
        for k in range(self.first_live, len(self.gusts)):
            g = self.gusts[k]
            # A finished gust needs no more samples: its windows are past, and the gust after
            # it has completed (so its variant without a next gust will not be used).
            nxt_end = self.planned[k + 1][1] if k + 1 < len(self.planned) else math.inf
            if t[0] >= max(g.nxt, g.end + GUST_PEAK_AFTER_S, nxt_end - 1e-9):
                if k == self.first_live:
                    self.first_live += 1
                continue
            g.update(t, err)

    def finish(self, i: int, windows, t_last: float) -> dict | None:
        """Drone i's gust figures over the Result's ``windows`` that ended by ``t_last``."""
        if not windows or not math.isfinite(t_last):
            return None
        complete = [w for w in windows if w[1] <= t_last + 1e-9]
        gusts = [self.gusts[k].figures(i, k + 1 < len(complete))
                 for k in range(min(len(complete), len(self.gusts))) if self.gusts[k].d_n]
        if not gusts:
            return None
        rec = [g["recovery_time_s"] for g in gusts]
        rms = np.array([g["rms_deviation_m"] for g in gusts])
        return {"per_gust": gusts,
                "rms_deviation_m": float(np.sqrt(np.mean(np.square(rms)))),
                "peak_deviation_m": max(g["peak_deviation_m"] for g in gusts),
                "max_recovery_time_s": None if None in rec else max(rec)}
