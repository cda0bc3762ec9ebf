"""Reading a TOML file with errors that name the file (scenarios and gain files alike)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

from mjquad import validate


def read(path: Path, error: type[ValueError], what: str = "file") -> dict[str, Any]:
    """Parses ``path``; any failure raises ``error`` with one line naming the file.

    Args:
        path: The TOML file.
        error: Exception type to raise (a ValueError subclass).
        what: Noun for a missing file ("gain file", ...).
    """
    text = validate.text_file(path, error, what)  # (a byte-order mark is not TOML)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: invalid TOML: {e}{_quoted_line(text, e)}") from None


def _quoted_line(text: str, err: tomllib.TOMLDecodeError) -> str:
    """``: 'the offending line'`` of a parse error (it names the key and value), or ""."""
    lineno = getattr(err, "lineno", None)  # (Python >= 3.14; before, only in the message)
    if lineno is None and (m := re.search(r"at line (\d+), column \d+", str(err))):
        lineno = int(m.group(1))
    if not lineno:
        return ""
    lines = text.splitlines()
    if not 1 <= lineno <= len(lines) or not lines[lineno - 1].strip():
        return ""
    line = lines[lineno - 1].strip()
    return f": {line[:80] + ' ...' if len(line) > 80 else line!r}"
