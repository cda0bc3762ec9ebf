"""One run of a sweep (:class:`Job`), the overrides it applies and what a worker receives.

A job names a scenario (built-in name or TOML path), a controller, a seed and a tuple of
overrides ``(dotted_key, value)``. :func:`materialise` turns it, on the driver, into a
:class:`Payload`: the scenario's parsed document with the overrides written in and the gain
file's text, both validated, so that a worker (a local process or a Ray node) needs nothing
but ``mjquad`` installed: no scenario or gain file, no working directory.

Overrides are applied to the parsed TOML document before validation, so the whole scenario is
checked again (cross-key rules included) and a bad key or value gives the loader's usual
one-line error ``<file>: <key> = <value>: <reason>``. A key is dotted
(``wind.speed_mps``); a number indexes an array of tables (``obstacles.0.center_m``).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mjquad.io import gains as gains_mod
from mjquad.io import scenario as scenario_mod
from mjquad.io.scenario import Scenario, ScenarioError
from mjquad.io.scenario_rules import departure_rule
from mjquad.io.schema import SchemaError

Override = tuple[str, Any]


@dataclass(frozen=True)
class Job:
    """One run of a sweep.

    Attributes:
        scenario: Built-in scenario name or path to a TOML file.
        controller: Controller flown (a name of :data:`mjquad.control.registry.CONTROLLERS`).
        seed: Seed of the run (>= 0).
        overrides: ``(dotted_key, value)`` pairs written into the scenario, e.g.
            ``(("wind.speed_mps", 5.0),)``; values as TOML parses them.
        gains: Gain preset name or file; None for the scenario's ``[controller] gains``.
        record: Write the run's ``.rrd`` recording and Result ``.npz``.
    """

    scenario: str
    controller: str
    seed: int
    overrides: tuple[Override, ...] = ()
    gains: str | None = None
    record: bool = False

    @property
    def job_id(self) -> str:
        """Stable id, ``<scenario stem>_<controller>_seed<seed>_<10 hex>``: the hex digits
        hash scenario, controller, seed, overrides and gains (not ``record``), so the same
        run always has the same id (what resuming a sweep matches rows by)."""
        key = json.dumps([self.scenario, self.controller, self.seed,
                          [[k, v] for k, v in self.overrides], self.gains],
                         sort_keys=True, default=str)
        digest = hashlib.sha1(key.encode()).hexdigest()[:10]
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "-", Path(self.scenario).stem) or "scenario"
        return f"{stem}_{self.controller}_seed{self.seed}_{digest}"


@dataclass(frozen=True)
class Payload:
    """What a worker needs to fly a job, as plain data (pickles; ships to a Ray node).

    Attributes:
        job: The job.
        document: The scenario's parsed TOML with the overrides written in.
        source: The scenario file (names it in messages and in ``Scenario.source``).
        default_name: The scenario's name when the document gives none (the file's stem).
        gains_text: Text of the gain file flown.
        gains_source: Where that text was read from.
    """

    job: Job
    document: dict[str, Any]
    source: str
    default_name: str
    gains_text: str
    gains_source: str

    def scenario(self) -> Scenario:
        """The validated scenario (raises ScenarioError, though :func:`materialise` has
        already checked it)."""
        return scenario_mod.from_dict(copy.deepcopy(self.document), source=self.source,
                                      default_name=self.default_name)


# ---------------------------------------------------------------------------------- values

def parse_value(text: str) -> Any:
    """A TOML literal (``5``, ``2.5``, ``true``, ``"pid"``, ``[1, 2]``, ``{drone = 0}``); text
    that is no TOML literal is taken as a bare string (``pid``), which the scenario's own
    checks then accept or reject."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def parse_assignment(text: str, flag: str = "--set") -> tuple[str, str]:
    """``section.key=value`` -> (``section.key``, ``value`` text).

    Raises:
        ValueError: one line naming the flag and the text, without ``=`` or key.
    """
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key or not re.fullmatch(r"[A-Za-z0-9_]+(\.[A-Za-z0-9_]+)*", key):
        raise ValueError(f"{flag} {text!r}: expected section.key=value")
    if not value.strip():
        raise ValueError(f"{flag} {text!r}: no value after '='")
    return key, value


def parse_set(text: str) -> Override:
    """One ``--set section.key=value``."""
    key, value = parse_assignment(text, "--set")
    return key, parse_value(value)


def parse_grid(text: str) -> tuple[str, tuple[Any, ...]]:
    """One ``--grid section.key=v1,v2,...``: the values as a TOML array's items (so
    ``[0, 0],[5, 5]`` gives two vectors), else split at top-level commas.

    Raises:
        ValueError: for a repeated value or no value.
    """
    key, value = parse_assignment(text, "--grid")
    try:
        values = tuple(tomllib.loads(f"v = [{value}]")["v"])
    except tomllib.TOMLDecodeError:
        values = tuple(parse_value(v) for v in _split_top(value))
    if not values:
        raise ValueError(f"--grid {text!r}: no values")
    seen = [json.dumps(v, sort_keys=True, default=str) for v in values]
    if len(set(seen)) != len(seen):
        raise ValueError(f"--grid {text!r}: a value is given twice")
    return key, values


def _split_top(text: str) -> list[str]:
    """``text`` split at the commas outside brackets and braces."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    return [p for p in [*parts, cur] if p.strip()]


#: Most seeds one sweep may select (a million runs).
MAX_SEEDS = 1_000_000


def parse_seeds(text: str) -> tuple[int, ...]:
    """``0:20`` (20 seeds, 0 to 19, like a Python range), ``7``, or a comma list of both
    (``0:5,10``).

    Raises:
        ValueError: one line naming ``--seeds`` and the text.
    """
    seeds: list[int] = []
    try:
        for part in text.split(","):
            a, sep, b = part.strip().partition(":")
            lo, hi = (int(a), int(b)) if sep else (int(a), int(a) + 1)
            if hi - lo > MAX_SEEDS - len(seeds):
                raise OverflowError
            seeds += range(lo, hi)
    except OverflowError:
        raise ValueError(f"--seeds = {text}: selects more than {MAX_SEEDS} seeds") from None
    except ValueError:
        raise ValueError(f"--seeds = {text}: expected START:STOP (STOP excluded), an integer, "
                         "or a comma list of these") from None
    if not seeds:
        raise ValueError(f"--seeds = {text}: selects no seed (STOP must exceed START)")
    if min(seeds) < 0:
        raise ValueError(f"--seeds = {text}: seeds must be integers >= 0")
    if max(seeds) > scenario_mod.MAX_SEED:
        raise ValueError(f"--seeds = {text}: seeds must be <= {scenario_mod.MAX_SEED} "
                         "(2**32 - 1)")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds = {text}: a seed is given twice")
    return tuple(seeds)


def grid_jobs(scenario: str, controllers: Sequence[str], seeds: Sequence[int], *,
              sets: Sequence[Override] = (),
              grid: Sequence[tuple[str, Sequence[Any]]] = (), gains: str | None = None,
              record: bool = False) -> list[Job]:
    """Every combination, in the order controllers x grid (first key slowest) x seeds.

    Raises:
        ValueError: for a key given twice (in ``sets``, ``grid`` or both).
    """
    keys = [k for k, _ in sets] + [k for k, _ in grid]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise ValueError(f"--set/--grid {dup[0]}: the key is given twice")
    if "seed" in keys:
        raise ValueError("--set/--grid seed: the seeds come from --seeds (--seeds 5 for one)")
    combos = list(itertools.product(*[[(k, v) for v in vs] for k, vs in grid]))
    return [Job(scenario=str(scenario), controller=c, seed=int(s),
                overrides=tuple(sets) + tuple(combo), gains=gains, record=record)
            for c in controllers for combo in combos for s in seeds]


# ---------------------------------------------------------------------------------- payload

def apply_overrides(document: dict[str, Any], overrides: Iterable[Override],
                    source: str) -> dict[str, Any]:
    """A deep copy of ``document`` with each dotted key set to its value.

    Raises:
        ScenarioError: ``<source>: <key> = <value>: <reason>`` when a key runs through a
            value that is no table, or indexes past an array of tables.
    """
    doc = copy.deepcopy(document)
    for key, value in overrides:
        node: Any = doc
        parts = key.split(".")
        for depth, part in enumerate(parts):
            here = ".".join(parts[:depth])
            last = depth == len(parts) - 1
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise ScenarioError(f"{source}: {key} = {_show(value)}: {here} has "
                                        f"{len(node)} entries, {part!r} is not an index")
                if last:
                    node[int(part)] = value
                else:
                    node = node[int(part)]
                continue
            if not isinstance(node, dict):
                raise ScenarioError(f"{source}: {key} = {_show(value)}: {here} is a value, "
                                    "not a table")
            if last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
    return doc


def _show(value: Any) -> str:
    return json.dumps(value) if isinstance(value, str | list | dict) else str(value).lower() \
        if isinstance(value, bool) else str(value)


def scenario_with(name_or_path: str, overrides: Iterable[Override] = ()) -> Scenario:
    """The scenario with ``overrides`` written in, validated (see :func:`materialise`)."""
    return materialise(Job(name_or_path, "pid", 0, tuple(overrides)), gains=False).scenario()


def materialise(job: Job, *, gains: bool = True) -> Payload:
    """The job as a :class:`Payload`, validated on this machine.

    Args:
        job: The job.
        gains: Resolve and check the gain file (False: ``gains_text`` is empty).

    Raises:
        ScenarioError: the scenario, with the overrides, is invalid (one line).
        GainsError: the gain file is unknown or invalid.
        ValueError: the seed is outside 0 .. 2**32 - 1.
    """
    if not 0 <= job.seed <= scenario_mod.MAX_SEED:
        raise ValueError(f"seed = {job.seed}: must be an integer in 0 .. "
                         f"{scenario_mod.MAX_SEED}")
    path = scenario_mod.resolve(job.scenario)
    raw = scenario_mod.read_document(path)
    document = apply_overrides(raw, job.overrides, str(path))
    try:
        sc = scenario_mod.from_dict(copy.deepcopy(document), source=str(path),
                                    default_name=path.stem)
        try:
            departure_rule(sc, document)
        except SchemaError as e:
            raise ScenarioError(f"{path}: {e}") from None
    except ScenarioError as e:
        if not job.overrides:
            raise
        shown = ", ".join(f"{k}={_show(v)}" for k, v in job.overrides)
        raise ScenarioError(f"{e} (scenario overridden with {shown})") from None
    if not gains:
        return Payload(job, document, str(path), path.stem, "", "")
    where = (f"--gains = {job.gains!r}" if job.gains else
             f"{path}: controller.gains = {sc.controller.gains!r}")
    try:
        gains_path = gains_mod.resolve(job.controller, job.gains or sc.controller.gains)
        gains_mod.load(job.controller, gains_path)  # validated here; the text is shipped
    except gains_mod.GainsError as e:
        raise gains_mod.GainsError(f"{where}: {e}") from None
    return Payload(job=job, document=document, source=str(path), default_name=path.stem,
                   gains_text=gains_path.read_text(encoding="utf-8"),
                   gains_source=str(gains_path))
