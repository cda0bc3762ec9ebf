"""Reading a TOML file with errors that name the file (scenarios and gain files alike)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any


def read(path: Path, error: type[ValueError], what: str = "file") -> dict[str, Any]:
    """Parses ``path``; any failure raises ``error`` with one line naming the file.

    Args:
        path: The TOML file.
        error: Exception type to raise (a ValueError subclass).
        what: Noun for a missing file ("gain file", ...).
    """
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise error(f"{path}: cannot read: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: invalid TOML: {e}") from None
