"""The gain-tuning convergence shown in the report: a small run of :func:`mjquad.tuning.tune`
with every evaluated batch's best cost kept.

The report runs the ``quick`` budget (25 simplex evaluations, then 4 generations of 12); the
paper's Table 4 budget (population 200, 800 generations) is ``mjquad tune --controller
pid|backstepping --loop all --budget paper --workers 2``, about 4 min per controller on 2
cores (``--loop mission``, the scenarios' flights, about 9.5 min). The shipped ``tuned``
presets come from the mission loop; their headers state the command, cost and evaluations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mjquad import tuning
from mjquad.io import gains as gains_mod
from mjquad.resources import resource


class _HistoryEvaluator(tuning.Evaluator):
    """An Evaluator that keeps (evaluations so far, best cost of the batch) per call."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.history: list[tuple[int, float]] = []

    def costs(self, X: np.ndarray):
        f, terms = super().costs(X)
        self.history.append((self.evaluations, float(np.min(f))))
        return f, terms


@dataclass(frozen=True)
class Convergence:
    """One tuning run's history.

    Attributes:
        controller, loop, budget, seed: What was tuned, with which budget and seed.
        evaluations: Evaluations done after each batch, (B,).
        best_cost: Best cost found so far after each batch, (B,).
        simplex_evaluations: Evaluations of the simplex stage (the rest is evolution).
        before_cost, after_cost: Cost of the start gains and of the result.
        wall_time_s: Wall-clock time of the run, s.
    """

    controller: str
    loop: str
    budget: str
    seed: int
    evaluations: np.ndarray
    best_cost: np.ndarray
    simplex_evaluations: int
    before_cost: float
    after_cost: float
    wall_time_s: float


def run(controller: str, loop: str, *, budget: str = "quick", seed: int = 0,
        start: str = "default") -> Convergence:
    """Tunes ``controller``'s ``loop`` from the ``start`` preset and keeps the history."""
    t0 = time.perf_counter()
    ev = _HistoryEvaluator(controller, loop, gains_mod.load(controller, start))
    simplex = {"n": 0}

    def progress(stage: str, k: int, best: float, median: float) -> None:
        if stage == "simplex":
            simplex["n"] = ev.evaluations

    try:
        res = tuning.tune(ev, budget=budget, seed=seed, progress=progress)
    finally:
        ev.close()
    ev.history.pop()  # tune's last call re-measures the result (not a search step)
    n = np.array([k for k, _ in ev.history])
    best = np.minimum.accumulate(np.array([f for _, f in ev.history]))
    return Convergence(controller, loop, budget, seed, n, best, simplex["n"],
                       res.before_cost, res.after_cost, time.perf_counter() - t0)


def shipped_tuning(controller: str) -> str:
    """The header of the shipped ``tuned`` preset (how the paper-budget tuning was run)."""
    path = resource("gains") / f"{controller}_tuned.toml"
    lines = [ln[2:] for ln in path.read_text().splitlines() if ln.startswith("# ")]
    return " ".join(lines)
