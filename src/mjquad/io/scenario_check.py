"""Checks of a Scenario given in code (``dataclasses.replace`` or the constructor bypass the
loader's checks) and of a seed given beside it: the same rules and one-line messages as a
scenario file gets."""

from __future__ import annotations

from typing import Any

import numpy as np

from mjquad.io.scenario import MAX_SEED, Scenario, ScenarioError
from mjquad.io.schema import SchemaError, dump
from mjquad.io.schema import load as load_schema


def check(sc: Scenario) -> Scenario:
    """A Scenario made or changed in code (``dataclasses.replace``) checked as the loader
    checks each key of a document (type, range, finite), plus what the build needs to hold
    together (the leader in the team, one custom offset per drone, the control period a
    whole number of physics steps); returns it unchanged. The loader's other cross-key rules
    (safe spacing, obstacles clear of the start, events before the end, ...) are a file's:
    a program may fly such a team on purpose, as a test of what happens.

    Raises:
        ScenarioError: naming the first bad key and value; TypeError for no Scenario.
    """
    if not isinstance(sc, Scenario):
        raise TypeError(f"expected a Scenario (e.g. mjquad.io.scenario.load('hover')), got "
                        f"{type(sc).__name__} {sc!r:.60}")
    where = f"scenario {sc.name!r} ({sc.source})"
    try:
        load_schema(Scenario, dump(sc), defaults={"name": sc.name, "source": sc.source})
        t, ph = sc.team, sc.physics
        if t.leader >= t.size:
            raise SchemaError("team.leader", t.leader, f"must be < team.size = {t.size}")
        if t.offsets_m and len(t.offsets_m) != t.size:
            raise SchemaError("team.offsets_m", [list(o) for o in t.offsets_m],
                              f"needs one offset per drone (team.size = {t.size})")
        ratio = ph.control_timestep_s / ph.timestep_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise SchemaError("physics.control_timestep_s", ph.control_timestep_s,
                              f"must be an integer multiple of physics.timestep_s = "
                              f"{ph.timestep_s}")
    except SchemaError as e:
        raise ScenarioError(f"{where}: {e}") from None
    return sc


def check_seed(seed: Any, name: str = "seed") -> int:
    """``seed`` if it is an integer in 0 .. :data:`MAX_SEED` (numpy integers too); ``name``
    is what the message calls it (``--seed`` on a command line).

    Raises:
        ValueError: naming the seed.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) \
            or not 0 <= int(seed) <= MAX_SEED:
        raise ValueError(f"{name} = {seed!r}: must be an integer in 0 .. {MAX_SEED} "
                         "(2**32 - 1)")
    return int(seed)
