"""Gain tuning as in the seed: Nelder–Mead simplex for starting gains, then an evolutionary
search at the paper's budget (population 200, crossover 0.8, 800 generations), with every
candidate flown on the real MuJoCo model.

A generation is one batched rollout: one world holds a drone per candidate and test (spaced
far apart, so they never touch), and one vectorised controller with a gain row per drone flies
them all (:class:`Evaluator`). A batch gives the same costs as each candidate flown alone (a
test checks this).

The evolutionary stage is scipy's ``differential_evolution``: binomial crossover with the
paper's rate of 0.8, ``rng`` an explicit ``np.random.Generator``, and the whole population
evaluated in one vectorised call (see README for why not pymoo or DEAP).

Objective per test (the seed's: the MSE between reference and output, without overshoot):
``mse`` is the mean squared error of the stepped variable over the test, divided by the
step squared; ``overshoot`` is the overshoot as a fraction of the step, weighted by
:data:`OVERSHOOT_WEIGHT`; ``unstable`` is :data:`UNSTABLE_PENALTY` for a candidate that
crashed or left the test's envelope (it never stops the run).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import signal
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from mjquad import sim
from mjquad.control.base import Controller
from mjquad.parts import Episode, TeamParts
from mjquad.physics.arena import TeamArena
from mjquad.physics.rotations import euler_zyx, quat_from_euler_zyx
from mjquad.state import TeamState
from mjquad.task import TeamTask
from mjquad.team.reference import FixedReference

OVERSHOOT_WEIGHT = 5.0
UNSTABLE_PENALTY = 100.0
TEST_DURATION_S = 4.0
#: Candidates per rollout world (see :class:`Evaluator`).
CHUNK_SIZE = 50
SPACING_M = 25.0

#: Tests: (name, stepped quantity, step size). Altitude in m, angles in rad, x in m.
TESTS = {"altitude": ("z", 1.0), "roll": ("roll", 0.1), "yaw": ("yaw", 0.2), "x": ("x", 2.0)}
LOOP_TESTS = {"altitude": ("altitude",), "attitude": ("roll", "yaw"), "position": ("x",),
              "all": ("altitude", "roll", "yaw", "x")}


@dataclass(frozen=True)
class Gene:
    """One tuned number: a gain-file field (or some of its elements), searched in log space."""

    field: str
    index: tuple[int, ...] = ()  # elements of a tuple field set together; () for a scalar
    negative: bool = False  # the gain is negative (the FL-PD rate gains K)


GENES = {
    ("pid", "altitude"): (Gene("z_kp"), Gene("z_kd"), Gene("z_ki")),
    ("pid", "attitude"): (Gene("K", (0, 1), True), Gene("W", (0, 1)), Gene("K", (2,), True),
                          Gene("W", (2,))),
    ("pid", "position"): (Gene("xy_kp"), Gene("xy_kd")),
    ("backstepping", "altitude"): (Gene("alpha", (6,)), Gene("alpha", (7,))),
    ("backstepping", "attitude"): (Gene("alpha", (0, 2)), Gene("alpha", (1, 3)),
                                   Gene("alpha", (4,)), Gene("alpha", (5,))),
    ("backstepping", "position"): (Gene("alpha", (8, 10)), Gene("alpha", (9, 11))),
}


def genes_for(controller: str, loop: str) -> tuple[Gene, ...]:
    """The genes a loop tunes (``all`` is the union)."""
    if loop == "all":
        return tuple(g for part in ("altitude", "attitude", "position")
                     for g in GENES[(controller, part)])
    return GENES[(controller, loop)]


def encode(gains, genes: tuple[Gene, ...]) -> np.ndarray:
    """log(|gain|) of each gene, (D,)."""
    out = []
    for g in genes:
        v = getattr(gains, g.field)
        x = v[g.index[0]] if g.index else v
        out.append(np.log(abs(x)))
    return np.array(out)


def decode(x: np.ndarray, base, genes: tuple[Gene, ...]):
    """A gains object equal to ``base`` with the genes' values from ``x`` (log space)."""
    changes: dict[str, object] = {}
    for g, xi in zip(genes, x, strict=True):
        value = float(np.exp(xi)) * (-1.0 if g.negative else 1.0)
        if g.index:
            cur = list(changes.get(g.field, getattr(base, g.field)))
            for k in g.index:
                cur[k] = value
            changes[g.field] = tuple(cur)
        else:
            changes[g.field] = value
    return dataclasses.replace(base, **changes)


class _TestController(Controller):
    """Batched controller for the tests: rows in attitude tests track fixed desired angles with
    U1 = m g / (c phi c theta); rows that left their envelope get U = 0 (motors off)."""

    name = "tuning"

    def __init__(self, inner: Controller, attitude_rows: np.ndarray, rpy_d: np.ndarray,
                 start: np.ndarray) -> None:
        self.inner = inner
        self.params = inner.params
        self.att = attitude_rows
        self.rpy_d = rpy_d
        self.start = start
        self.failed = np.zeros(len(attitude_rows), dtype=bool)

    def reset(self, n: int) -> None:
        self.inner.reset(n)
        self.failed[:] = False

    def compute(self, meas, ref, dt_s):
        u = self.inner.compute(meas, ref, dt_s)
        if self.att.any():
            p = self.inner.params
            c = np.cos(meas.rpy_rad[:, 0]) * np.cos(meas.rpy_rad[:, 1])
            u_att = self.inner.attitude(meas, self.rpy_d, dt_s)
            u[self.att, 0] = p.mass_kg * p.gravity_mps2 / np.maximum(c[self.att], 0.2)
            u[self.att, 1:] = u_att[self.att]
        far = np.linalg.norm(meas.p_W - self.start, axis=1) > 15.0
        tilted = np.abs(meas.rpy_rad[:, :2]).max(axis=1) > 1.4
        self.failed |= far | tilted
        u[self.failed] = 0.0
        return u

    def attitude(self, meas, rpy_d: np.ndarray, dt_s: float) -> np.ndarray:
        return self.inner.attitude(meas, rpy_d, dt_s)


class Evaluator:
    """Costs of gain candidates from batched step-response rollouts.

    Args:
        controller: ``"pid"`` or ``"backstepping"``.
        loop: ``altitude``, ``attitude``, ``position`` or ``all``.
        base: Gains the genes modify (e.g. a preset).
        physics_timestep_s, control_timestep_s: As in the scenarios.
        duration_s: Closed-loop time of each test (>= 4 s).
        workers: Processes that fly the chunks of a population side by side (1: in this
            process).
        chunk_size: Candidates per rollout world. A population is always cut into chunks of
            this size, whatever the number of workers, so every candidate flies in the same
            world layout and the costs, bit for bit, and so the search, do not depend on
            ``workers``.
    """

    def __init__(self, controller: str, loop: str, base, *, physics_timestep_s: float = 0.005,
                 control_timestep_s: float = 0.01, duration_s: float = TEST_DURATION_S,
                 workers: int = 1, chunk_size: int = CHUNK_SIZE) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers!r}")
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size!r}")
        if loop not in LOOP_TESTS:
            raise ValueError(f"loop must be one of {', '.join(LOOP_TESTS)}, got {loop!r}")
        if duration_s < 4.0:
            raise ValueError(f"each evaluation flies >= 4 s, got duration_s = {duration_s!r}")
        self.controller, self.loop, self.base = controller, loop, base
        self.genes = genes_for(controller, loop)
        self.tests = LOOP_TESTS[loop]
        self.dt, self.cdt, self.duration = physics_timestep_s, control_timestep_s, duration_s
        self.evaluations = 0
        #: Compiled worlds by team size: (physics, task), built once and reused.
        self.worlds: dict[int, tuple] = {}
        self.workers, self.chunk_size = workers, chunk_size
        self._pool: ProcessPoolExecutor | None = None

    def costs(self, X: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Total cost (P,) and its named terms, each (P,), for P candidates (P, D)."""
        X = np.atleast_2d(X)
        chunks = [X[k:k + self.chunk_size] for k in range(0, len(X), self.chunk_size)]
        if self.workers > 1 and len(chunks) > 1:
            parts = list(self._executor().map(_worker_terms, chunks))
        else:
            parts = [self.chunk_terms(c) for c in chunks]
        terms = {k: np.concatenate([part[k] for part in parts]) for k in parts[0]}
        self.evaluations += len(X)
        return sum(terms.values()), terms

    def close(self) -> None:
        """Stops the worker processes (if any)."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            args = (self.controller, self.loop, self.base, self.dt, self.cdt, self.duration)
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker, initargs=args)
        return self._pool

    def chunk_terms(self, X: np.ndarray) -> dict[str, np.ndarray]:
        """The named cost terms, each (P,), of P candidates flown in one world."""
        P, T = len(X), len(self.tests)
        run = self._rollout(X)
        y, start, step = run["y"], run["start"], run["step"]
        frac = (y - start[None]) / step[None]
        mse = np.mean((start + step - y) ** 2, axis=0) / step**2
        overshoot = np.maximum(0.0, frac.max(axis=0) - 1.0)
        bad = run["failed"]
        mse = np.where(bad, 0.0, mse)
        terms = {"mse": mse, "overshoot": OVERSHOOT_WEIGHT * np.where(bad, 0.0, overshoot),
                 "unstable": np.where(bad, UNSTABLE_PENALTY, 0.0)}
        return {k: v.reshape(P, T).sum(axis=1) for k, v in terms.items()}

    def step_metrics(self, gains) -> dict[str, dict]:
        """Rise time, overshoot, settling time and MSE of each test for one gain set."""
        from mjquad.io.stepresponse import step_metrics

        run = self._rollout(encode(gains, self.genes)[None], base=gains)
        return {name: step_metrics(run["t"], run["y"][:, k], run["start"][k] + run["step"][k],
                                   y0=run["start"][k]).as_dict()
                for k, name in enumerate(self.tests)}

    def _rollout(self, X: np.ndarray, base=None) -> dict[str, np.ndarray]:
        """Flies every candidate x test in one world; returns the stepped signals."""
        base = self.base if base is None else base
        P, T = len(X), len(self.tests)
        gains = [decode(x, base, self.genes) for x in X]
        n = P * T
        side = int(np.ceil(np.sqrt(n)))
        grid = np.array([[SPACING_M * (k % side), SPACING_M * (k // side), 3.0]
                         for k in range(n)])
        quantity = [TESTS[self.tests[k % T]][0] for k in range(n)]
        q = np.array(quantity)
        step = np.array([TESTS[self.tests[k % T]][1] for k in range(n)])
        target = grid.copy()
        target[:, 2] += np.where(q == "z", step, 0.0)
        target[:, 0] += np.where(q == "x", step, 0.0)
        rpy_d = np.zeros((n, 3))
        rpy_d[:, 0] = np.where(q == "roll", step, 0.0)
        rpy_d[:, 2] = np.where(q == "yaw", step, 0.0)
        rows = [gains[k // T] for k in range(n)]
        state = TeamState(grid, quat_from_euler_zyx(np.zeros((n, 3))), np.zeros((n, 3)),
                          np.zeros((n, 3)))
        physics, task = self._world(n, state)
        made = _TestController(sim.make_controller(self.controller, rows, task.params),
                               np.isin(q, ("roll", "yaw")), rpy_d, grid)
        task.set_episode(reference=FixedReference.hold(target), controller=made,
                         episode=Episode(state, initial_rotor_rpm="hover"))
        # composer's own loop (Environment.reset/step) minus observables and recompiling:
        # the same TeamTask hooks, in the same order, on a world compiled once per size.
        with physics.reset_context():
            task.initialize_episode(physics, None)
        action = np.zeros(0)
        n_sub = int(round(self.cdt / self.dt))
        for _ in range(int(round(self.duration / self.cdt))):
            task.before_step(physics, action, None)
            for _ in range(n_sub):
                task.before_substep(physics, action, None)
                physics.step()
            task.after_step(physics, None)
        tr = task.log.freeze()
        y = _quantity(tr, quantity)
        start = np.where(q == "z", grid[:, 2], np.where(q == "x", grid[:, 0], 0.0))
        failed = made.failed.copy()
        failed[list(task.crashed)] = True
        failed |= ~np.all(np.isfinite(y), axis=0)
        return {"t": tr.t_s, "y": y, "start": start, "step": step, "failed": failed}

    def _world(self, n: int, state: TeamState):
        """A compiled world of n drones and its task, built once per size and reused."""
        cache = self.worlds
        if n not in cache:
            arena = TeamArena(n_drones=n, physics_timestep_s=self.dt)
            physics = sim.compile_arena(arena)
            parts = TeamParts(params=sim.vehicle_params(physics, arena),
                              reference=FixedReference.hold(state.p_W))
            task = TeamTask(arena, parts, Episode(state, initial_rotor_rpm="hover"),
                            control_timestep_s=self.cdt, end_on_crash=False)
            cache[n] = (physics, task)
        return cache[n]


_WORKER: Evaluator | None = None


def _init_worker(controller: str, loop: str, base, dt: float, cdt: float,
                 duration: float) -> None:
    """Worker process set-up: its own evaluator (and worlds); Ctrl-C is the parent's to handle."""
    global _WORKER
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER = Evaluator(controller, loop, base, physics_timestep_s=dt, control_timestep_s=cdt,
                        duration_s=duration)


def _worker_terms(X: np.ndarray) -> dict[str, np.ndarray]:
    return _WORKER.chunk_terms(X)


def _quantity(tr, quantity: list[str]) -> np.ndarray:
    """The stepped variable of each drone over time, (T, n)."""
    rpy = euler_zyx(tr.q_WB.reshape(-1, 4)).reshape(tr.q_WB.shape[0], -1, 3)
    cols = {"z": tr.p_W[:, :, 2], "x": tr.p_W[:, :, 0], "roll": rpy[:, :, 0],
            "yaw": rpy[:, :, 2]}
    return np.column_stack([cols[q][:, k] for k, q in enumerate(quantity)])


ProgressFn = Callable[[str, int, float, float], None]

BUDGETS = {
    # simplex evaluations, population, generations, crossover (the seed's Table 4 for "paper")
    "paper": {"simplex_evals": 200, "population": 200, "generations": 800, "crossover": 0.8},
    "quick": {"simplex_evals": 25, "population": 12, "generations": 4, "crossover": 0.8},
}
SEARCH_DECADES = 1.0  # genes range over [preset / 10, preset * 10]


@dataclass
class TuneResult:
    """Outcome of :func:`tune`."""

    gains: object
    before_cost: float
    after_cost: float
    before_terms: dict[str, float]
    after_terms: dict[str, float]
    simplex_cost: float
    evaluations: int
    generations: int
    interrupted: bool


class _StopRequestedError(Exception):
    """Raised inside the search when a stop was requested (caught by :func:`tune`)."""


def tune(evaluator: Evaluator, *, budget: str = "quick", seed: int = 0,
         progress: ProgressFn | None = None,
         stop: Callable[[], object] | None = None) -> TuneResult:
    """Nelder–Mead from the preset, then differential evolution seeded from the simplex.

    ``stop`` is polled before each batch of evaluations (one simplex point, one generation);
    when it returns a truthy value (:meth:`mjquad.io.interrupt.StopSignals.requested` after
    SIGINT / SIGTERM), or on KeyboardInterrupt, the search ends and the best gains so far are
    returned with ``interrupted`` set. Same evaluator, budget and seed give the same result.
    """
    from scipy.optimize import differential_evolution, minimize

    if budget not in BUDGETS:
        raise ValueError(f"budget must be one of {', '.join(BUDGETS)}, got {budget!r}")
    b = BUDGETS[budget]
    x0 = encode(evaluator.base, evaluator.genes)
    lo, hi = x0 - SEARCH_DECADES * np.log(10), x0 + SEARCH_DECADES * np.log(10)
    best = {"x": x0.copy(), "f": np.inf}

    def evaluate(X: np.ndarray) -> np.ndarray:
        if stop is not None and stop():
            raise _StopRequestedError
        f, _ = evaluator.costs(np.clip(X, lo, hi))
        k = int(np.argmin(f))
        if f[k] < best["f"]:
            best["x"], best["f"] = np.clip(X[k], lo, hi).copy(), float(f[k])
        return f

    before, before_terms = evaluator.costs(x0[None])
    best["f"] = float(before[0])
    interrupted, generations = False, 0
    simplex_cost = best["f"]
    try:
        res = minimize(lambda x: float(evaluate(x[None])[0]), x0, method="Nelder-Mead",
                       bounds=list(zip(lo, hi, strict=True)),
                       options={"maxfev": b["simplex_evals"], "xatol": 1e-4, "fatol": 1e-6,
                                "initial_simplex": x0 + np.vstack(
                                    [np.zeros(len(x0)), 0.3 * np.eye(len(x0))])})
        simplex_cost = float(res.fun)
        if progress:
            progress("simplex", int(res.nfev), simplex_cost, simplex_cost)
        rng = np.random.default_rng(seed)
        init = best["x"] + 0.3 * rng.standard_normal((b["population"], len(x0)))
        init[0] = best["x"]
        init = np.clip(init, lo, hi)

        def callback(intermediate_result) -> bool:
            nonlocal generations
            generations += 1
            if progress:
                progress("evolution", generations, float(intermediate_result.fun),
                         float(np.median(intermediate_result.population_energies)))
            return False

        differential_evolution(lambda X: evaluate(X.T), list(zip(lo, hi, strict=True)),
                               maxiter=b["generations"], init=init,
                               recombination=b["crossover"], mutation=(0.5, 1.0),
                               rng=np.random.default_rng(seed + 1), vectorized=True,
                               updating="deferred", polish=False, tol=0.0, atol=0.0,
                               callback=callback)
    except (KeyboardInterrupt, _StopRequestedError):
        interrupted = True
    gains = decode(best["x"], evaluator.base, evaluator.genes)
    after, after_terms = evaluator.costs(best["x"][None])
    return TuneResult(
        gains=gains, before_cost=float(before[0]), after_cost=float(after[0]),
        before_terms={k: float(v[0]) for k, v in before_terms.items()},
        after_terms={k: float(v[0]) for k, v in after_terms.items()},
        simplex_cost=simplex_cost, evaluations=evaluator.evaluations,
        generations=generations, interrupted=interrupted)
