"""Checks of a Scenario given in code (``dataclasses.replace`` or the constructor bypass the
loader's checks) and of a seed given beside it: the same rules and one-line messages as a
scenario file gets."""

from __future__ import annotations

from typing import Any

import numpy as np

from mjquad.io.scenario import MAX_SEED, Physics, Scenario, from_dict
from mjquad.io.schema import dump


def check(sc: Scenario) -> Scenario:
    """A Scenario made or changed in code (``dataclasses.replace``) validated as
    :func:`from_dict` validates a document: every key's value and the cross-key rules (not
    the file-only ones, and a failure or reconfiguration after the end is allowed: a run
    shortened in code); returns it unchanged.

    Raises:
        ScenarioError: naming the first bad key and value; TypeError for no Scenario.
    """
    if not isinstance(sc, Scenario):
        raise TypeError(f"expected a Scenario (e.g. mjquad.io.scenario.load('hover')), got "
                        f"{type(sc).__name__} {sc!r:.60}")
    doc = dump(sc)
    if sc.physics.record_rate_hz == Physics().record_rate_hz:  # (the default: as if unset,
        del doc["physics"]["record_rate_hz"]  # so the control rate caps it, as in a file)
    from_dict(doc, source=f"scenario {sc.name!r} ({sc.source})", default_name=sc.name,
              events_by_end=False)
    return sc


def check_seed(seed: Any) -> int:
    """``seed`` if it is an integer in 0 .. :data:`MAX_SEED` (numpy integers too).

    Raises:
        ValueError: naming the seed.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) \
            or not 0 <= int(seed) <= MAX_SEED:
        raise ValueError(f"seed = {seed!r}: must be an integer in 0 .. {MAX_SEED} (2**32 - 1)")
    return int(seed)
