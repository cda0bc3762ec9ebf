"""Progress of a long run on stderr: simulated time, real-time factor, time left.

On a terminal, one bar redrawn in place (at most 4 times a second, from half a second of wall
time on, so short runs never show it). Elsewhere (a pipe, a log file, CI), a plain line every
``every_s`` seconds of wall time, the first after ``every_s``::

    progress: t = 25.20 / 60.00 s simulated (42 %), 14.1x real time, 2 s left

The real-time factor is simulated time over wall time since the first update, and the time
left is the simulated time still to go divided by it.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

#: Terminal bar: redraw period and delay before the first draw, s of wall time.
BAR_PERIOD_S, BAR_DELAY_S = 0.25, 0.5
BAR_WIDTH = 24


def format_duration(seconds: float) -> str:
    """``42 s``, ``3 min 05 s`` or ``2 h 07 min``; ``?`` when unknown."""
    if not seconds >= 0 or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


class Progress:
    """Reports a run's progress; call it with the simulated time after each control step.

    Args:
        total_s: Simulated time the run will reach, s (> 0).
        stream: Where to write (default stderr).
        quiet: Write nothing.
        tty: Draw a bar (True) or plain lines (False); default: whether ``stream`` is a
            terminal.
        every_s: Wall time between plain lines, s (> 0).
        clock: Wall clock in s (tests pass a fake one).

    Raises:
        ValueError: for a non-positive ``total_s`` or ``every_s``.
    """

    def __init__(self, total_s: float, *, stream: TextIO | None = None, quiet: bool = False,
                 tty: bool | None = None, every_s: float = 10.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not total_s > 0:
            raise ValueError(f"progress total_s must be > 0, got {total_s!r}")
        if not every_s > 0:
            raise ValueError(f"progress every_s must be > 0, got {every_s!r}")
        self.total_s = float(total_s)
        self.stream = sys.stderr if stream is None else stream
        self.quiet = quiet
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.every_s = float(every_s)
        self.clock = clock
        self.lines = 0  # plain lines written
        self._start_wall: float | None = None
        self._start_sim = 0.0
        self._next = 0.0
        self._drawn = False

    def __call__(self, t_s: float) -> None:
        """Notes the simulated time ``t_s`` (s) reached; writes when one is due."""
        if self.quiet:
            return
        now = self.clock()
        if self._start_wall is None:
            self._start_wall, self._start_sim = now, float(t_s)
            self._next = now + (BAR_DELAY_S if self.tty else self.every_s)
            return
        if now < self._next:
            return
        self._next = now + (BAR_PERIOD_S if self.tty else self.every_s)
        if self.tty:
            self.stream.write("\r" + self.bar(t_s, now) + "\x1b[K")
            self._drawn = True
        else:
            self.stream.write(self.line(t_s, now) + "\n")
            self.lines += 1
        self.stream.flush()

    def rates(self, t_s: float, now: float) -> tuple[float, float]:
        """(real-time factor, wall time left in s) at simulated time ``t_s`` and wall ``now``."""
        wall = now - (self._start_wall if self._start_wall is not None else now)
        rtf = (t_s - self._start_sim) / wall if wall > 0 else float("nan")
        left = (self.total_s - t_s) / rtf if rtf > 0 else float("inf")
        return rtf, max(0.0, left)

    def line(self, t_s: float, now: float) -> str:
        """The plain progress line."""
        rtf, left = self.rates(t_s, now)
        pct = 100.0 * min(1.0, t_s / self.total_s)
        return (f"progress: t = {t_s:.2f} / {self.total_s:.2f} s simulated ({pct:.0f} %), "
                f"{rtf:.1f}x real time, {format_duration(left)} left")

    def bar(self, t_s: float, now: float) -> str:
        """The terminal bar."""
        rtf, left = self.rates(t_s, now)
        frac = min(1.0, t_s / self.total_s)
        filled = int(BAR_WIDTH * frac)
        return (f"[{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {100 * frac:3.0f} %  "
                f"t {t_s:.1f}/{self.total_s:.1f} s  {rtf:.1f}x real time  "
                f"{format_duration(left)} left")

    def close(self) -> None:
        """Ends the bar's line (so the next output starts on a fresh line)."""
        if self._drawn and not self.quiet:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self._drawn = False
