"""What every ``mjquad`` command does with its outputs and exit codes: check a path can be
written before a long run, turn a failed write into a one-line error, say how a run was
interrupted.

Exit codes: :data:`EXIT_OK` the run completed; :data:`EXIT_USAGE` bad input (one line on
stderr); :data:`EXIT_RUN_FAILED` the run ended early, its outputs still written.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

EXIT_OK, EXIT_USAGE, EXIT_RUN_FAILED = 0, 2, 3
T = TypeVar("T")


def check_writable(path: Path, flag: str) -> None:
    """Fails before a long run, not after it, when an output cannot be written: the folder
    must take a new file (a probe file of another name is created in it and removed, so a
    folder that refuses files, on a read-only or virtual file system, is found out here; the
    output itself is not touched) and an existing output must be writable.

    Args:
        path: The output file (a pipe or device such as /dev/stdout is fine).
        flag: The command-line flag that named it (for the message).

    Raises:
        ValueError: one line naming the flag, the path and why (the command exits 2).
    """
    try:
        if path.exists() and path.is_dir():
            raise ValueError(f"{flag} = {path}: is a directory, expected a file path")
        if blocker := next((a for a in path.parents if a.exists() and not a.is_dir()), None):
            raise ValueError(f"cannot write {path} ({flag}): {blocker} is a file, not a folder")
        if path.exists():  # a file, pipe or device: writable as it is
            if not os.access(path, os.W_OK):
                raise ValueError(f"cannot write {path} ({flag}): permission denied")
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=".mjquad-probe-"):
            pass
    except OSError as e:
        raise ValueError(f"cannot write {path} ({flag}): {e.strerror or e}") from None


def write_or_fail(write: Callable[[], T], path: Path) -> T:
    """Runs a writer of ``path``; an OSError becomes a one-line ValueError (exit 2)."""
    try:
        return write()
    except OSError as e:
        raise ValueError(f"cannot write {path}: {e.strerror or e}") from None


def interrupted(signals, what: str) -> None:
    """The one stderr line of an interrupted command (``signals``: its
    :class:`~mjquad.io.interrupt.StopSignals`)."""
    print(f"mjquad: interrupted by {signals.name or 'a stop request'} {what}", file=sys.stderr,
          flush=True)
