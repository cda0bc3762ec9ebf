"""Gain files (TOML): presets shipped in ``gains/`` or a user's file; validated on load.

A gain file holds one table named after the controller (``[pid]``); its keys are the fields of
that controller's gains dataclass (:data:`mjquad.control.registry.CONTROLLERS`), loaded by the
generic loader of :mod:`mjquad.io.schema`: fields without a default are required, numbers
become floats, lists of numbers tuples of floats, strings stay strings. The dataclass's own
``__post_init__`` then checks the values' ranges.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from mjquad.control.registry import CONTROLLERS
from mjquad.io import schema, tomlfile
from mjquad.resources import resource


class GainsError(ValueError):
    """A gain file is unreadable or invalid; the message names file, key and value."""


def resolve(controller: str, name_or_path: str | Path) -> Path:
    """A preset name (``default`` -> ``gains/pid_default.toml``) or a path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    preset = resource("gains") / f"{controller}_{name_or_path}.toml"
    if preset.exists():
        return preset
    known = sorted(x.stem.removeprefix(controller + "_")
                   for x in resource("gains").glob(f"{controller}_*.toml"))
    raise GainsError(f"unknown {controller} gains preset {str(name_or_path)!r} "
                     f"(presets: {', '.join(known) or 'none'}; or give a .toml path)")


def load(controller: str, name_or_path: str | Path) -> Any:
    """Loads the ``[controller]`` table of a gain file into that controller's gains dataclass."""
    _check_controller(controller)
    path = resolve(controller, name_or_path)
    return from_dict(controller, tomlfile.read(path, GainsError, "gain file"), source=str(path))


def from_dict(controller: str, raw: dict[str, Any], *, source: str = "<memory>") -> Any:
    """Builds and validates gains from a parsed document (see :func:`load`).

    Args:
        controller: A name in :data:`mjquad.control.registry.CONTROLLERS`.
        raw: The parsed document; only its ``[controller]`` table is read.
        source: File name that prefixes error messages.

    Raises:
        GainsError: one line, ``<file>: <key> = <value>: <reason>`` for a bad key, or
            ``<file>: <reason>`` for a range the gains dataclass rejects.
    """
    _check_controller(controller)
    if controller in raw and not isinstance(raw[controller], dict):
        err = schema.SchemaError(controller, raw[controller], f"must be a table ([{controller}])")
        raise GainsError(f"{source}: {err}")
    if controller not in raw:
        raise GainsError(f"{source}: missing table [{controller}]")
    try:
        return schema.load(CONTROLLERS[controller].gains_type, raw[controller],
                           path=controller)
    except (TypeError, ValueError) as e:  # SchemaError, or the dataclass's __post_init__
        raise GainsError(f"{source}: {e}") from None


def _check_controller(controller: str) -> None:
    if controller not in CONTROLLERS:
        raise GainsError(f"no gains for controller {controller!r} "
                         f"(known: {', '.join(CONTROLLERS)})")


def dump(controller: str, gains: Any, header: str = "") -> str:
    """TOML text of a gains object (what ``mjquad tune --out`` writes)."""
    lines = [f"# {line}" for line in header.splitlines()] + [f"[{controller}]"]
    for f in dataclasses.fields(gains):
        v = getattr(gains, f.name)
        if isinstance(v, str):
            lines.append(f'{f.name} = "{v}"')
        elif isinstance(v, tuple):
            lines.append(f"{f.name} = [{', '.join(repr(float(x)) for x in v)}]")
        else:
            lines.append(f"{f.name} = {float(v)!r}")
    return "\n".join(lines) + "\n"
