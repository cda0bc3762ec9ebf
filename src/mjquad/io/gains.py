"""Gain files (TOML): presets shipped in ``gains/`` or a user's file; validated on load."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from mjquad.control.backstepping import BacksteppingGains
from mjquad.control.pid import PIDGains
from mjquad.io import tomlfile
from mjquad.resources import resource


class GainsError(ValueError):
    """A gain file is unreadable or invalid; the message names file, key and value."""


_TYPES = {"pid": PIDGains, "backstepping": BacksteppingGains}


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
    if controller not in _TYPES:
        raise GainsError(f"no gains for controller {controller!r} (known: {', '.join(_TYPES)})")
    path = resolve(controller, name_or_path)
    return from_dict(controller, tomlfile.read(path, GainsError, "gain file"), source=str(path))


def from_dict(controller: str, raw: dict[str, Any], *, source: str = "<memory>") -> Any:
    """Builds and validates gains from a parsed document (see :func:`load`)."""
    cls = _TYPES[controller]
    if controller not in raw or not isinstance(raw[controller], dict):
        raise GainsError(f"{source}: missing table [{controller}]")
    table = raw[controller]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key, value in table.items():
        if key not in fields:
            raise GainsError(f"{source}: {controller}.{key} = {value!r}: unknown key "
                             f"(known: {', '.join(fields)})")
    missing = [n for n, f in fields.items()
               if n not in table and f.default is dataclasses.MISSING]
    if missing:
        raise GainsError(f"{source}: [{controller}] missing key(s) {', '.join(missing)}")
    kwargs = {}
    for key, value in table.items():
        if isinstance(value, list):
            if not value or not all(_is_num(v) for v in value):
                raise GainsError(f"{source}: {controller}.{key} = {value!r}: "
                                 "must be a list of numbers")
            kwargs[key] = tuple(float(v) for v in value)
        elif isinstance(value, str):
            kwargs[key] = value
        elif _is_num(value):
            kwargs[key] = float(value)
        else:
            raise GainsError(f"{source}: {controller}.{key} = {value!r}: must be a number")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise GainsError(f"{source}: {e}") from None


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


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
