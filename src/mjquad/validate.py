"""Checks of what a user hands in: constructor arguments given in code (the scenario files
have their own schema, :mod:`mjquad.io.schema`) and the text files they name. Each returns
the value in its working type or raises a one-line ``ValueError`` naming the argument (or
file) and the value. NaN fails every range (its comparisons are all false); booleans are not
numbers here."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np


def _real(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def number(name: str, v: Any, *, lo: float | None = None, above: float | None = None,
           finite: bool = True) -> float:
    """``v`` as a float: a real number, finite (unless ``finite`` is False), >= ``lo`` and
    > ``above`` where given."""
    ok = _real(v) and not math.isnan(v) and (not finite or math.isfinite(v))
    ok = ok and (lo is None or v >= lo) and (above is None or v > above)
    if not ok:
        bound = (f" >= {lo:g}" if lo is not None else "") + (f" > {above:g}"
                                                              if above is not None else "")
        raise ValueError(f"{name} = {v!r}: must be a {'finite ' if finite else ''}"
                         f"number{bound}")
    return float(v)


def integer(name: str, v: Any, *, lo: int) -> int:
    """``v`` as an int: an integer (not a float with no fraction, not a bool) >= ``lo``."""
    if not (isinstance(v, int | np.integer) and not isinstance(v, bool) and v >= lo):
        raise ValueError(f"{name} = {v!r}: must be an integer >= {lo}")
    return int(v)


def vector(name: str, v: Any, size: int, *, nonzero: bool = False) -> np.ndarray:
    """``v`` as a float array of ``size`` finite numbers (not all zero when ``nonzero``)."""
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (size,) or not np.isfinite(a).all() \
            or (nonzero and not np.any(a)):
        what = f"{size} finite numbers" + (", not all zero" if nonzero else "")
        raise ValueError(f"{name} = {v!r}: must be {what}")
    return a


def text_file(path: Path, error: type[ValueError] = ValueError, what: str = "file") -> str:
    """The UTF-8 text of ``path`` (a byte-order mark dropped); any failure raises ``error``
    with one line naming the file and why (``what`` names the kind of file expected)."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, expected a {what}") from None
    except UnicodeDecodeError as e:
        raise error(f"{path}: cannot read: not UTF-8 text (byte {e.object[e.start]:#04x} at "
                    f"offset {e.start})") from None
    except OSError as e:
        raise error(f"{path}: cannot read: {e.strerror or e}") from None
