"""Regenerates tests/golden/*.json: every built-in scenario x both controllers at seed 0.

Run only when a change alters the physics on purpose, and say why in the commit message:
    python tests/golden/regenerate.py
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

HERE = Path(__file__).parent


def golden_runs() -> list[tuple[str, str]]:
    """(scenario, controller) pairs of the golden set."""
    from mjquad.resources import scenario_dir

    names = sorted(p.stem for p in scenario_dir().glob("*.toml"))
    return [(n, c) for n in names for c in ("pid", "backstepping")]


def metrics_of(name: str, controller: str) -> dict:
    """The metrics document of one golden run, as written to JSON."""
    from mjquad import sim
    from mjquad.io import metrics, scenario

    result = sim.run(scenario.load(name), controller=controller, seed=0)
    return json.loads(json.dumps(metrics.clean(metrics.compute(result))))


def main() -> int:
    os.environ.setdefault("MUJOCO_GL", "disable")
    for name, controller in golden_runs():
        doc = metrics_of(name, controller)
        (HERE / f"{name}_{controller}.json").write_text(
            json.dumps(doc, indent=2, sort_keys=True) + "\n")
        print(name, controller, doc["status"], flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
