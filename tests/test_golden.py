"""Behaviour is unchanged: every built-in scenario x controller at seed 0 gives the stored
metrics (every field but the wall-clock ones, to 1e-9 relative)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

GOLDEN = Path(__file__).parent / "golden"
WALL_CLOCK = {"wall_time_s", "real_time_factor"}
RTOL = 1e-9


def _cases() -> list[tuple[str, str]]:
    return sorted(tuple(p.stem.rsplit("_", 1)) for p in GOLDEN.glob("*.json"))


def _compare(got, want, path: str, diffs: list[str]) -> None:
    if isinstance(want, dict):
        if not isinstance(got, dict) or set(got) != set(want):
            diffs.append(f"{path}: keys {sorted(got) if isinstance(got, dict) else got!r} "
                         f"!= {sorted(want)}")
            return
        for k in want:
            if k not in WALL_CLOCK:
                _compare(got[k], want[k], f"{path}.{k}", diffs)
    elif isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            diffs.append(f"{path}: length {len(got) if isinstance(got, list) else got!r} "
                         f"!= {len(want)}")
            return
        for k, (g, w) in enumerate(zip(got, want, strict=True)):
            _compare(g, w, f"{path}[{k}]", diffs)
    elif isinstance(want, float) and not isinstance(got, bool) and isinstance(got, int | float):
        if not math.isclose(got, want, rel_tol=RTOL, abs_tol=1e-12):
            diffs.append(f"{path}: {got!r} != {want!r}")
    elif got != want:
        diffs.append(f"{path}: {got!r} != {want!r}")


def test_golden_set_covers_every_builtin_scenario_and_controller():
    from mjquad.resources import scenario_dir

    names = {p.stem for p in scenario_dir().glob("*.toml")}
    assert set(_cases()) == {(n, c) for n in names for c in ("pid", "backstepping")}


@pytest.mark.slow
@pytest.mark.parametrize(("name", "controller"), _cases())
def test_metrics_match_the_golden_run(name, controller):
    from mjquad import sim
    from mjquad.io import metrics, scenario

    result = sim.run(scenario.load(name), controller=controller, seed=0)
    got = json.loads(json.dumps(metrics.clean(metrics.compute(result))))
    want = json.loads((GOLDEN / f"{name}_{controller}.json").read_text())
    diffs: list[str] = []
    _compare(got, want, f"{name}/{controller}", diffs)
    assert not diffs, "\n".join(diffs[:20])
