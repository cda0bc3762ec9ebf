"""A small schema layer: frozen dataclasses declare TOML keys once; one loader validates them.

A key is a dataclass field whose metadata holds its check, unit and a one-line doc (see
:func:`key`); its default is the field's default, a field without one is a required key. A
field whose type is a dataclass is a nested table (:func:`section`), a tuple of dataclasses an
array of tables (:func:`tables`). :func:`load` walks a class against a parsed TOML table:
unknown keys, failed checks and missing keys raise :class:`SchemaError`, whose text is
``<key> = <value>: <reason>``; values are coerced to the annotated types (int -> float, lists
-> tuples, nested lists -> tuples of tuples). Fields without metadata (the controllers' gains
dataclasses) get a check inferred from their type.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from collections.abc import Callable, Iterable, Mapping
from pathlib import PurePath
from typing import Any, TypeVar

T = TypeVar("T")
Check = Callable[[Any], str | None]
"""A check returns None for a good value, else the reason (``"must be a number > 0"``)."""


class SchemaError(ValueError):
    """A key failed; ``str(err)`` is ``<key> = <value>: <reason>`` (callers prefix the file).

    Attributes:
        key: Dotted path of the key, e.g. ``physics.timestep_s`` or ``obstacles[0]``.
        value: The offending value, as read (or as loaded, for rules on loaded values).
        reason: Why it is rejected.
    """

    def __init__(self, key: str, value: Any, reason: str) -> None:
        super().__init__(f"{key} = {show(value)}: {reason}")
        self.key, self.value, self.reason = key, value, reason


def show(value: Any) -> str:
    """A value as error messages print it: TOML-like booleans and tables, quoted strings."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


# ---------------------------------------------------------------------------------- checks

#: Largest magnitude a scenario number may have (positions, speeds, sizes, noise...): far
#: beyond any experiment, and small enough that squares and products stay finite.
MAX_MAGNITUDE = 1e9
TOO_BIG = f"must be a number of magnitude <= {MAX_MAGNITUDE:g}"


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _big(v: Any) -> bool:
    return _num(v) and abs(v) > MAX_MAGNITUDE


def _int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def positive(v: Any) -> str | None:
    """A finite number > 0 (at most :data:`MAX_MAGNITUDE`)."""
    return TOO_BIG if _big(v) else None if _num(v) and v > 0 else "must be a number > 0"


def non_negative(v: Any) -> str | None:
    """A finite number >= 0 (at most :data:`MAX_MAGNITUDE`)."""
    return TOO_BIG if _big(v) else None if _num(v) and v >= 0 else "must be a number >= 0"


def number(v: Any) -> str | None:
    """Any finite number of magnitude at most :data:`MAX_MAGNITUDE`."""
    return TOO_BIG if _big(v) else None if _num(v) else "must be a finite number"


def real(v: Any) -> str | None:
    """Any finite number (the check inferred for a ``float`` field without metadata)."""
    return None if _num(v) else "must be a number"


def numbers(v: Any) -> str | None:
    """A non-empty list of finite numbers (inferred for a tuple-of-floats field)."""
    return None if isinstance(v, list) and v and all(map(_num, v)) else \
        "must be a list of numbers"


def integer(v: Any) -> str | None:
    """Any integer (inferred for an ``int`` field)."""
    return None if _int(v) else "must be an integer"


def count(v: Any) -> str | None:
    """An integer >= 1."""
    return None if _int(v) and v >= 1 else "must be an integer >= 1"


def index(v: Any) -> str | None:
    """An integer >= 0."""
    return None if _int(v) and v >= 0 else "must be an integer >= 0"


def text(v: Any) -> str | None:
    """A string."""
    return None if isinstance(v, str) else "must be a string"


def boolean(v: Any) -> str | None:
    """``true`` or ``false``."""
    return None if isinstance(v, bool) else "must be true or false"


def one_of(options: Iterable[str] | Callable[[], Iterable[str]]) -> Check:
    """One of ``options``: names, or a function returning them (read at check time, so a
    registry can be imported lazily)."""
    def check(v: Any) -> str | None:
        names = tuple(options() if callable(options) else options)
        return None if v in names else f"must be one of {', '.join(names)}"
    return check


def vector(n: int | tuple[int, ...], elem: Check = number) -> Check:
    """A list of ``n`` (or any of the lengths in ``n``) values passing ``elem``."""
    sizes = (n,) if isinstance(n, int) else n

    def check(v: Any) -> str | None:
        if not isinstance(v, list) or len(v) not in sizes or any(elem(x) for x in v):
            big = next((k for k, x in enumerate(v) if _big(x)), None) \
                if isinstance(v, list) else None
            return f"must be a list of {' or '.join(map(str, sizes))} numbers" + (
                "" if big is None else f" (item {big} {TOO_BIG})")
        return None
    return check


def list_of(item: Check) -> Check:
    """A list whose items pass ``item``; the reason names the first bad item."""
    def check(v: Any) -> str | None:
        if not isinstance(v, list):
            return "must be a list"
        for k, x in enumerate(v):
            err = item(x)
            if err:
                return f"item {k} {err}"
        return None
    return check


def all_of(*checks: Check) -> Check:
    """Passes when every check passes; the reason is the first failure's."""
    def check(v: Any) -> str | None:
        return next((err for c in checks if (err := c(v))), None)
    return check


# ---------------------------------------------------------------------------------- fields

def key(default: Any = dataclasses.MISSING, *, check: Check, doc: str, unit: str = "",
        pad: bool = False) -> Any:
    """A TOML key: a dataclass field carrying its check, unit and doc.

    Args:
        default: Value when the key is absent; omit it for a required key.
        check: Validates the value as read from TOML (see the checks above).
        doc: One line saying what the key means.
        unit: SI unit of the value ("s", "m/s", "kg/m^3"), "" if it has none.
        pad: Fixed-length float tuples read from shorter lists are padded with 0.0
            (``[x, y]`` -> ``(x, y, 0.0)``).
    """
    meta = {"check": check, "doc": doc, "unit": unit, "pad": pad}
    return dataclasses.field(default=default, metadata=meta)


def section(cls: type, *, doc: str) -> Any:
    """A nested table (``[physics]``) loaded into the dataclass ``cls``; absent -> defaults."""
    return dataclasses.field(default_factory=cls, metadata={"table": cls, "doc": doc})


def tables(item: type, *, doc: str, into: Callable[..., Any] | None = None) -> Any:
    """An array of tables (``[[obstacles]]``), each loaded into the dataclass ``item``.

    Args:
        item: Dataclass declaring the keys of one table.
        doc: One line saying what an entry means.
        into: Builds the stored entry from ``item``'s fields (keyword arguments) when the
            stored type is not ``item`` itself (e.g. a type that carries no metadata).
    """
    meta = {"tables": item, "into": into, "doc": doc}
    return dataclasses.field(default=(), metadata=meta)


def internal(default: Any, *, doc: str) -> Any:
    """A field that is not a TOML key (set by the caller through ``load(defaults=...)``)."""
    return dataclasses.field(default=default, metadata={"internal": True, "doc": doc})


@dataclasses.dataclass(frozen=True)
class Key:
    """One key of a schema class, as :func:`load` sees it.

    Attributes:
        name: The key (the field name).
        kind: ``"value"``, ``"table"`` or ``"tables"``.
        type: The field's resolved annotation.
        check: Validates a ``"value"`` key (None for tables).
        doc: One-line description ("" when the field has no metadata).
        unit: SI unit, "" if none.
        required: The field has no default.
        default: The default value (``dataclasses.MISSING`` when required).
        pad: Pad short float lists to the annotated length.
        item: Dataclass of a nested table or of an array's entries.
        into: Builder of an array's stored entries, or None.
    """

    name: str
    kind: str
    type: Any
    check: Check | None
    doc: str
    unit: str
    required: bool
    default: Any
    pad: bool = False
    item: type | None = None
    into: Callable[..., Any] | None = None


@functools.cache
def keys(cls: type) -> tuple[Key, ...]:
    """The TOML keys of the dataclass ``cls``: plain values, then tables, then arrays.

    Args:
        cls: A dataclass; :func:`internal` fields are left out.

    Returns:
        One :class:`Key` per key, values first, each group in field order (the order
        "unknown key" messages list them in).

    Raises:
        TypeError: a field has no metadata and a type no check can be inferred for.
    """
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        meta, tp = f.metadata, hints[f.name]
        if meta.get("internal"):
            continue
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING \
            else f.default
        common = {"name": f.name, "type": tp, "doc": meta.get("doc", ""),
                  "unit": meta.get("unit", ""), "required": required, "default": default}
        if "table" in meta or dataclasses.is_dataclass(tp):
            out.append(Key(kind="table", check=None, item=meta.get("table", tp), **common))
        elif "tables" in meta:
            out.append(Key(kind="tables", check=None, item=meta["tables"], into=meta["into"],
                           **common))
        else:
            out.append(Key(kind="value", check=meta.get("check") or _infer(tp, cls, f.name),
                           pad=meta.get("pad", False), **common))
    order = {"value": 0, "table": 1, "tables": 2}
    return tuple(sorted(out, key=lambda k: order[k.kind]))


def _infer(tp: Any, cls: type, name: str) -> Check:
    """The check of a field declared without metadata, from its type."""
    simple = {float: real, int: integer, bool: boolean, str: text}
    if tp in simple:
        return simple[tp]
    if typing.get_origin(tp) is tuple and all(a in (float, Ellipsis) for a in typing.get_args(tp)):
        return numbers
    raise TypeError(f"{cls.__name__}.{name}: no check for type {tp!r}; declare it with key()")


def document(cls: type[T]) -> type[T]:
    """Class decorator: appends a Google-style ``Attributes:`` section built from the keys'
    docs, units and defaults to the docstring (so ``help()`` shows them; declared once)."""
    lines = []
    for k in keys(cls):
        unit = f" [{k.unit}]" if k.unit else ""
        default = f" (default {show(k.default)})" if k.kind == "value" and not k.required else ""
        lines.append(f"    {k.name}: {k.doc}{unit}{default}.")
    cls.__doc__ = (cls.__doc__ or "").rstrip() + "\n\nAttributes:\n" + "\n".join(lines) + "\n"
    return cls


# ---------------------------------------------------------------------------------- loading

def load(cls: type[T], raw: Any, *, path: str = "",
         defaults: Mapping[str, Any] | None = None) -> T:
    """Validates the table ``raw`` against the keys of ``cls`` and builds an instance.

    Args:
        cls: A dataclass whose fields are the keys (see :func:`key`).
        raw: The parsed table (a dict from :mod:`tomllib`).
        path: Dotted path of ``raw`` in the document ("" for the document itself); it
            prefixes the keys in error messages.
        defaults: Values for keys absent from ``raw`` (these keys are then not required) and
            for :func:`internal` fields.

    Returns:
        The instance, values coerced to the annotated types.

    Raises:
        SchemaError: the first unknown key, bad value or missing key.
    """
    if not isinstance(raw, dict):
        raise SchemaError(path, raw, "must be a table")
    spec = {k.name: k for k in keys(cls)}
    prefix = f"{path}." if path else ""
    values: dict[str, Any] = {}
    for name, value in raw.items():
        k = spec.get(name)
        if k is None:
            raise SchemaError(prefix + name, value, f"unknown key (known: {', '.join(spec)})")
        if k.kind == "value":
            err = k.check(value)
            if err:
                raise SchemaError(prefix + name, value, err)
            values[name] = _coerce(k.type, value, k.pad)
    for k in spec.values():
        if k.name not in raw or k.kind == "value":
            continue
        if k.kind == "table":
            values[k.name] = load(k.item, raw[k.name], path=prefix + k.name)
            continue
        items = raw[k.name]
        if not isinstance(items, list):
            raise SchemaError(prefix + k.name, items,
                              f"must be an array of tables ([[{prefix + k.name}]])")
        loaded = [load(k.item, t, path=f"{prefix}{k.name}[{j}]") for j, t in enumerate(items)]
        if k.into is not None:
            loaded = [k.into(**{f.name: getattr(x, f.name) for f in dataclasses.fields(x)})
                      for x in loaded]
        values[k.name] = tuple(loaded)
    defaults = defaults or {}
    missing = [k.name for k in spec.values()
               if k.required and k.name not in raw and k.name not in defaults]
    if missing:
        raise SchemaError(path or "<document>", raw, f"missing key(s) {', '.join(missing)}")
    return cls(**{**{n: v for n, v in defaults.items() if n not in raw}, **values})


def _coerce(tp: Any, value: Any, pad: bool = False) -> Any:
    """``value`` (already checked) as the type ``tp``: int -> float, lists -> tuples."""
    if tp is float:
        return float(value)
    if typing.get_origin(tp) is tuple and isinstance(value, list):
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, pad) for v in value)
        if pad and len(value) < len(args) and all(a is float for a in args):
            value = [*value, *[0.0] * (len(args) - len(value))]
        if len(value) != len(args):  # a gains tuple of the wrong length: __post_init__ says
            return tuple(_coerce(args[0], v, pad) for v in value)
        return tuple(_coerce(a, v, pad) for a, v in zip(args, value, strict=True))
    return value


def dump(obj: Any) -> dict[str, Any]:
    """The TOML-like document of a schema instance (the inverse of :func:`load`): tuples and
    arrays as lists, numpy scalars as Python numbers, nested tables and arrays of tables as
    dicts and lists; :func:`load` of it validates every value an instance was given in
    code (``dataclasses.replace`` bypasses the checks)."""
    out: dict[str, Any] = {}
    for k in keys(type(obj)):
        value = getattr(obj, k.name)
        if k.kind == "table":
            out[k.name] = dump(value) if dataclasses.is_dataclass(value) else value
        elif k.kind == "tables":
            out[k.name] = ([t if isinstance(t, dict) or not dataclasses.is_dataclass(t) else
                            {f.name: _plain(getattr(t, f.name))
                             for f in dataclasses.fields(k.item)} for t in value]
                           if isinstance(value, tuple | list) else value)
        else:
            out[k.name] = _plain(value)
    return out


def _plain(value: Any) -> Any:
    """``value`` as TOML's types: tuples and arrays as lists, numpy scalars as numbers."""
    if hasattr(value, "tolist"):  # a numpy array or scalar
        value = value.tolist()
    if isinstance(value, PurePath):  # (a gain file given as a Path)
        return str(value)
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value
