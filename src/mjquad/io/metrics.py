"""Named metrics of a run, as written to the metrics JSON (null where a figure does not apply)."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from mjquad.io.accumulate import MetricsAccumulator, obstacle_distance, separation_per_sample
from mjquad.io.result import Result

__all__ = ["attach", "clean", "compute", "min_pairwise_separation", "obstacle_distance",
           "write_json"]


def min_pairwise_separation(p_W: np.ndarray, active: np.ndarray) -> float | None:
    """Smallest distance between two active drones over all samples, m (None if N < 2)."""
    T, N, _ = p_W.shape
    if N < 2 or T == 0:
        return None
    best = float(separation_per_sample(p_W, np.asarray(active, dtype=bool)).min())
    return best if np.isfinite(best) else None


def attach(result: Result) -> Result:
    """Returns ``result`` with its ``metrics`` filled in."""
    return dataclasses.replace(result, metrics=compute(result))


def compute(result: Result) -> dict[str, Any]:
    """The metrics document of a run, from the Result alone.

    The trajectory is measured as one block by the streaming
    :class:`~mjquad.io.accumulate.MetricsAccumulator` (the same code measures a streamed run
    block by block). A Result whose trajectory is decimated (``sample_stride > 1``, a long
    streamed run) cannot be measured again: its metrics were accumulated at the full control
    rate during the run and are returned as stored.

    Raises:
        ValueError: for a decimated Result without stored metrics.
    """
    if result.sample_stride > 1:
        if not result.metrics:
            raise ValueError(f"{result.scenario}: the trajectory is decimated (every "
                             f"{result.sample_stride} control steps) and no metrics were stored")
        return copy.deepcopy(result.metrics)
    acc = MetricsAccumulator.for_result(result)
    acc.update(result.trajectory)
    return acc.finish(result)


def write_json(metrics: dict[str, Any], path: str | Path) -> Path:
    """Writes the metrics document (non-finite numbers become null)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(clean(metrics), indent=2) + "\n")
    return path


def clean(x: Any) -> Any:
    """``x`` with numpy scalars as Python numbers and non-finite floats as None (JSON-ready)."""
    if isinstance(x, dict):
        return {k: clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [clean(v) for v in x]
    if isinstance(x, float | np.floating):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x
