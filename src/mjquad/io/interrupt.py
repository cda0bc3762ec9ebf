"""Stopping long commands cleanly on SIGINT (Ctrl-C) or SIGTERM.

A :class:`StopSignals` context installs handlers that only *record* the signal; the long loop
(:func:`mjquad.sim.execute`, :func:`mjquad.tuning.tune`, ...) polls :meth:`StopSignals.requested`
at a safe point (after a control step, between batches of evaluations) and ends there, so a
run is never cut inside a MuJoCo step or half-way through writing a file. The command then
writes what it has and exits with :attr:`StopSignals.exit_code` (128 + the signal number: 130
for SIGINT, 143 for SIGTERM, the shell convention).

Any long command should run inside ``with StopSignals() as stop:`` and pass ``stop.requested``
to the loop it drives.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType

#: The signals that ask a run to stop.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
    """Records SIGINT / SIGTERM instead of dying; restores the previous handlers on exit.

    Outside the main thread (where Python cannot install handlers) the context is inert:
    :meth:`requested` stays False and the default behaviour applies.

    Attributes:
        signum: The first signal received, or None.
        count: How many stop signals arrived.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.count = 0
        self._previous: dict[int, object] = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for s in STOP_SIGNALS:
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous.clear()

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is None:
            self.signum = signum
        self.count += 1

    def requested(self) -> bool:
        """Whether a stop signal has arrived (cheap: called after every control step)."""
        return self.signum is not None

    def reason(self) -> str:
        """The signal's name once one arrived (truthy), else "" (a ``stop`` callable for
        :func:`mjquad.sim.execute`, which puts the name in the run's message)."""
        return self.name

    @property
    def name(self) -> str:
        """The signal's name (``SIGINT``), or an empty string when none arrived."""
        return signal.Signals(self.signum).name if self.signum is not None else ""

    @property
    def exit_code(self) -> int:
        """128 + the signal number (130 for SIGINT, 143 for SIGTERM); 0 when none arrived."""
        return 128 + self.signum if self.signum is not None else 0
