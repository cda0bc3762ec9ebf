"""Locations of the files that ship with mjquad (model, scenarios, data).

An installed wheel carries them under ``mjquad/_resources``; a source checkout has them at the
repository root. Both are looked up, in that order, and a missing file is an error.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
_CANDIDATES = (_PACKAGE_DIR / "_resources", _PACKAGE_DIR.parents[1])


def resource(*parts: str) -> Path:
    """Path of a shipped file or folder, e.g. ``resource("models", "os4.xml")``.

    Raises:
        FileNotFoundError: when neither the installed nor the source location has it.
    """
    for root in _CANDIDATES:
        path = root.joinpath(*parts)
        if path.exists():
            return path
    tried = ", ".join(str(root.joinpath(*parts)) for root in _CANDIDATES)
    raise FileNotFoundError(f"mjquad resource {'/'.join(parts)!r} not found (tried {tried})")


def os4_model_path() -> Path:
    """The OS4 vehicle MJCF."""
    return resource("models", "os4.xml")


def thrust_table_path() -> Path:
    """The seed's Table 2 (thrust against rotor speed) as CSV."""
    return resource("data", "table2_thrust_rpm.csv")


def scenario_dir() -> Path:
    """Folder of the built-in scenario TOML files."""
    return resource("scenarios")
