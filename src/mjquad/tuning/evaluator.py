"""Costs of gain candidates from batched rollouts on the real MuJoCo model.

A rollout world holds a drone per candidate and test (spaced far apart, so they never touch),
and one vectorised controller with a gain row per drone flies them all. Tests that start in
the air and tests that start on the floor fly in separate rollouts (a world's episode has
one initial rotor speed). A batch gives the same costs as each candidate flown alone (a test
checks this).

Cost terms per test, summed over the loop's tests (see :mod:`mjquad.tuning.cases`):

- ``mse``: the mean squared error of the stepped variable (of the altitude over the take-off,
  for a mission test) divided by the step squared;
- ``overshoot``: the overshoot as a fraction of the step times :data:`OVERSHOOT_WEIGHT` (for
  a mission test's take-off, plus :data:`OVERSHOOT_EXCESS_WEIGHT` times the part beyond
  :data:`OVERSHOOT_LIMIT`);
- ``tracking``: the mean squared distance from the reference over a mission test's leg (or
  hold), per the case's ``track_scale_m`` squared;
- ``gust``: the mean squared distance from the hover point over the gust test, per
  :data:`GUST_SCALE_M` squared;
- ``oscillation``: the mean squared body rate over the last seconds of a mission test (from
  :data:`~mjquad.tuning.cases.SETTLED_FROM_S`), per :data:`OSCILLATION_SCALE_RADPS` squared;
- ``saturation``: the share of control steps in which the commanded U cannot be allocated
  within the rotors' thrust range, times :data:`SATURATION_WEIGHT`;
- ``unstable``: :data:`UNSTABLE_PENALTY` for a candidate that crashed or left the test's
  envelope (its motors are cut; the search goes on).
"""

from __future__ import annotations

import functools
import multiprocessing
import signal
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from mjquad import sim
from mjquad.factories import aero_parts
from mjquad.io.log import FieldLog
from mjquad.io.scenario import Physics
from mjquad.parts import Episode, TeamParts
from mjquad.physics.arena import TeamArena
from mjquad.physics.mixer import Mixer
from mjquad.physics.rotations import euler_zyx, quat_from_euler_zyx
from mjquad.physics.wind import StillAir
from mjquad.state import Reference, TeamState
from mjquad.task import TeamTask
from mjquad.team.reference import FixedReference
from mjquad.tuning.case_control import CaseController
from mjquad.tuning.cases import (
    DEPART_S,
    HOVER_Z_M,
    LOOP_TESTS,
    MISSION_DURATION_S,
    SETTLED_FROM_S,
    TESTS,
    CaseReference,
    OneGust,
)
from mjquad.tuning.fused import FusedFlight
from mjquad.tuning.genes import decode, encode, genes_for

OVERSHOOT_WEIGHT = 5.0
#: Mission tests: overshoot beyond this fraction (inside the README's 5 % target) costs
#: OVERSHOOT_EXCESS_WEIGHT more per unit, a soft limit.
OVERSHOOT_LIMIT, OVERSHOOT_EXCESS_WEIGHT = 0.04, 50.0
UNSTABLE_PENALTY = 100.0
SATURATION_WEIGHT = 2.0
#: About the default PID's RMS deviation in the ``wind`` scenario's gusts (0.2 m), so that
#: the gust term of a default-like candidate is of order 1.
GUST_SCALE_M = 0.2
#: Body rate of a cruise that has not settled, rad/s.
OSCILLATION_SCALE_RADPS = 0.05
TEST_DURATION_S = 4.0
#: Candidates per rollout world (see :class:`Evaluator`).
CHUNK_SIZE = 50
SPACING_M = 25.0
#: What the costs read of a rollout's samples (the rest of the Trajectory is not logged).
LOGGED = ("t_s", "p_W", "q_WB", "w_B", "p_ref_W", "u")
TERMS = ("mse", "overshoot", "tracking", "gust", "oscillation", "saturation", "unstable")


class Evaluator:
    """Costs of gain candidates from batched test rollouts.

    Args:
        controller: ``"pid"`` or ``"backstepping"``.
        loop: ``altitude``, ``attitude``, ``position``, ``all`` (the seed's step tests) or
            ``mission`` (take-offs from the floor and legs, :mod:`mjquad.tuning.cases`).
        base: Gains the genes modify (e.g. a preset).
        physics_timestep_s, control_timestep_s: As in the scenarios.
        duration_s: Closed-loop time of each step test (>= 4 s); mission tests fly
            :data:`~mjquad.tuning.cases.MISSION_DURATION_S`.
        workers: Processes that fly the chunks of a population side by side (1: in this
            process).
        chunk_size: Candidates per rollout world. A population is always cut into chunks of
            this size, whatever the number of workers, so every candidate flies in the same
            world layout and the costs, bit for bit, and so the search, do not depend on
            ``workers``.
        fused: Fly each control step in one compiled call (:mod:`mjquad.tuning.fused`);
            False for the reference path, :class:`~mjquad.task.TeamTask`'s hooks (the costs
            agree to about 1e-12 for stable candidates; the reference path is bit for bit
            the scenarios' simulation).
    """

    def __init__(self, controller: str, loop: str, base, *, physics_timestep_s: float = 0.005,
                 control_timestep_s: float = 0.01, duration_s: float = TEST_DURATION_S,
                 workers: int = 1, chunk_size: int = CHUNK_SIZE, fused: bool = True) -> None:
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
        #: Compiled worlds by team size and gust: (physics, task, landed height), built once.
        self.worlds: dict[tuple[int, bool], tuple] = {}
        self.workers, self.chunk_size, self.fused = workers, chunk_size, fused
        self._flights: dict[tuple[int, bool], FusedFlight] = {}  # fused drivers, per world
        self._references: dict[tuple[tuple[str, ...], int], CaseReference] = {}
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
            args = (self.controller, self.loop, self.base, self.dt, self.cdt, self.duration,
                    self.chunk_size, self.fused)
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker, initargs=args)
        return self._pool

    def chunk_terms(self, X: np.ndarray) -> dict[str, np.ndarray]:
        """The named cost terms, each (P,), of P candidates flown in one world per start and
        wind (:attr:`~mjquad.tuning.cases.Case.world`)."""
        P, T = len(X), len(self.tests)
        out = {k: np.zeros((P, T)) for k in TERMS}
        for world in dict.fromkeys(TESTS[name].world for name in self.tests):
            cols = [k for k, name in enumerate(self.tests) if TESTS[name].world == world]
            run = self.rollout(X, [self.tests[k] for k in cols])
            for term, v in case_terms(run).items():
                out[term][:, cols] = v.reshape(P, len(cols))
        return {k: v.sum(axis=1) for k, v in out.items()}

    def step_metrics(self, gains) -> dict[str, dict]:
        """Rise time, overshoot, settling time and MSE of each test for one gain set (of the
        altitude over the take-off, for a mission test)."""
        from mjquad.io.stepresponse import step_metrics

        x = encode(gains, self.genes)[None]
        out = {}
        for name in self.tests:
            if TESTS[name].kind == "gust":
                continue
            run = self.rollout(x, [name], base=gains)
            keep = run["step_window"][:, 0]
            out[name] = step_metrics(run["t"][keep], run["y"][keep, 0],
                                     run["start"][0] + run["step"][0],
                                     y0=run["start"][0]).as_dict()
        return out

    def rollout(self, X: np.ndarray, names: list[str], base=None) -> dict[str, np.ndarray]:
        """Flies every candidate x test in one world; the signals the costs are made of.

        Args:
            X: Candidates, (P, D) genes.
            names: Tests that share one world kind (:attr:`~mjquad.tuning.cases.Case.world`).
            base: Gains the genes modify (default: the evaluator's).

        Returns:
            For the n = P * len(names) drones (candidate-major): ``t`` (T,) s since the start;
            ``y`` (T, n) the stepped variable; ``start``, ``step`` (n,) its initial value and
            step; ``failed`` (n,); ``step_window``, ``leg`` (T, n) the samples of the step
            and of a mission test's leg; ``gust`` (n,) gust-test drones; ``error_m`` (T, n)
            distance from the reference; ``settled`` (T, n) a mission test's last seconds;
            ``rate2`` (T, n) the squared body rate, rad^2/s^2; ``saturated`` (T, n) whether
            the commanded U could not be allocated within the thrust range (the mixer's
            saturation count); ``track_scale_m`` and ``mission`` (n,).
        """
        base = self.base if base is None else base
        P, T = len(X), len(names)
        cases = [TESTS[names[k % T]] for k in range(P * T)]
        n = len(cases)
        floor, gust = cases[0].mission, cases[0].world[1]
        side = int(np.ceil(np.sqrt(n)))
        grid = np.array([[SPACING_M * (k % side), SPACING_M * (k // side), 0.0]
                         for k in range(n)])
        physics, task, z_landed = self._world(n, gust)
        start = grid + [0.0, 0.0, z_landed + 1e-4 if floor else HOVER_Z_M]
        q = np.array([c.quantity for c in cases])
        step = np.array([c.step for c in cases])
        target = start.copy()
        if floor:
            target[:, 2] = step  # the mission altitude above the floor
            step = step - start[:, 2]
        else:
            target[:, 2] += np.where(q == "z", step, 0.0)
            target[:, 0] += np.where(q == "x", step, 0.0)
        rpy_d = np.zeros((n, 3))
        rpy_d[:, 0] = np.where(q == "roll", step, 0.0)
        rpy_d[:, 2] = np.where(q == "yaw", step, 0.0)
        gains = [decode(x, base, self.genes) for x in X]
        rows = [gains[k // T] for k in range(n)]
        state = TeamState(start, quat_from_euler_zyx(np.zeros((n, 3))), np.zeros((n, 3)),
                          np.zeros((n, 3)))
        made = CaseController(
            functools.partial(sim.make_controller, self.controller, params=task.params), rows,
            np.array([c.attitude_only for c in cases]), rpy_d)
        legs = tuple((np.arange(j, n, T), TESTS[name].route(), grid)
                     for j, name in enumerate(names) if TESTS[name].mission)
        yaw_ref = np.where(q == "yaw", step, 0.0)
        # A function of the tests and the candidate count only: kept, with the references it
        # has computed, for the next rollout of this layout.
        reference = self._references.setdefault(
            (tuple(names), P), CaseReference(Reference.hold(target, yaw_ref), legs))
        task.set_episode(reference=reference, controller=made,
                         episode=Episode(state, initial_rotor_rpm=0.0 if floor else "hover"))
        steps = int(round((MISSION_DURATION_S if floor else self.duration) / self.cdt))
        with physics.reset_context():
            task.initialize_episode(physics, None)
        if self.fused:
            flight = self._flights.setdefault((n, gust), FusedFlight(physics, task))
            tr = flight.fly(made, reference, steps)
        else:
            # composer's own loop (Environment.reset/step) minus observables and recompiling:
            # the same TeamTask hooks, in the same order, on a world compiled once per size.
            action = np.zeros(0)
            n_sub = int(round(self.cdt / self.dt))
            for _ in range(steps):
                task.before_step(physics, action, None)
                for _ in range(n_sub):
                    task.before_substep(physics, action, None)
                    physics.step()
                task.after_step(physics, None)
            tr = task.log.freeze()
        y = _quantity(tr, q)
        origin = np.where(q == "z", start[:, 2], np.where(q == "x", start[:, 0], 0.0))
        failed = made.failed.copy()
        failed[list(task.crashed)] = True
        failed |= ~np.all(np.isfinite(y), axis=0) | ~np.all(np.isfinite(tr.p_W), axis=(0, 2))
        mixer = Mixer(task.params)
        exact = tr.u @ mixer.inverse.T  # (T, n, 4) rotor thrusts the commands ask for
        saturated = np.any((exact < mixer.t_min - 1e-9) | (exact > mixer.t_max + 1e-9), axis=2)
        t = tr.t_s - tr.t_s[0] + self.cdt  # time since the step, s
        window = np.full((len(t), n), not gust)
        if floor:
            window &= (t < DEPART_S)[:, None]
        return {"t": t, "y": y, "start": origin, "step": np.where(step == 0, 1.0, step),
                "failed": failed, "step_window": window,
                "leg": ~window if floor else np.zeros_like(window), "gust": np.full(n, gust),
                "error_m": np.linalg.norm(tr.p_W - tr.p_ref_W, axis=2),
                "settled": (t >= SETTLED_FROM_S)[:, None] & np.full(n, floor)[None],
                "rate2": np.sum(tr.w_B**2, axis=2),
                "track_scale_m": np.array([c.track_scale_m for c in cases]),
                "saturated": saturated, "mission": np.full(n, floor)}

    def _world(self, n: int, gust: bool = False):
        """A compiled world of n drones (in :class:`~mjquad.tuning.cases.OneGust` if
        ``gust``), its task and the landed height, built once per size and wind."""
        cache = self.worlds
        if (n, gust) not in cache:
            arena = TeamArena(n_drones=n, physics_timestep_s=self.dt)
            physics = sim.compile_arena(arena)
            params = sim.vehicle_params(physics, arena)
            model = physics.model.ptr
            z_landed = sim.landed_height_m(
                model, model.body(arena.drones[0].mjcf_model.model + "/").id)
            hold = np.zeros((n, 3)) + [0.0, 0.0, HOVER_Z_M]
            parts = TeamParts(params=params, reference=FixedReference.hold(hold),
                              aero=aero_parts(params, Physics()),
                              wind=OneGust() if gust else StillAir())
            state = TeamState(hold, quat_from_euler_zyx(np.zeros((n, 3))), np.zeros((n, 3)),
                              np.zeros((n, 3)))
            task = TeamTask(arena, parts, Episode(state, initial_rotor_rpm="hover"),
                            control_timestep_s=self.cdt, end_on_crash=False,
                            log_factory=functools.partial(FieldLog, fields=LOGGED))
            cache[(n, gust)] = (physics, task, z_landed)
        return cache[(n, gust)]


def case_terms(run: dict) -> dict[str, np.ndarray]:
    """Cost terms of each drone (n,) of a rollout."""
    y, start, step, win = run["y"], run["start"], run["step"], run["step_window"]
    frac = (y - start[None]) / step[None]
    err2 = (start + step - y) ** 2
    mse = np.divide(np.sum(np.where(win, err2, 0.0), axis=0), win.sum(axis=0) * step**2,
                    out=np.zeros(len(step)), where=win.any(axis=0))
    overshoot = np.maximum(0.0, np.where(win, frac, -np.inf).max(axis=0, initial=-np.inf) - 1.0)
    excess = np.where(run["mission"], np.maximum(0.0, overshoot - OVERSHOOT_LIMIT), 0.0)
    leg = run["leg"]
    n_leg = leg.sum(axis=0)
    tracking = np.divide(np.sum(np.where(leg, run["error_m"] ** 2, 0.0), axis=0), n_leg,
                         out=np.zeros(len(n_leg)), where=n_leg > 0) / run["track_scale_m"]**2
    gust = np.where(run["gust"], np.mean(run["error_m"] ** 2, axis=0), 0.0) / GUST_SCALE_M**2
    late = run["settled"]
    n_late = late.sum(axis=0)
    oscillation = np.divide(np.sum(np.where(late, run["rate2"], 0.0), axis=0), n_late,
                            out=np.zeros(len(n_late)), where=n_late > 0)
    oscillation /= OSCILLATION_SCALE_RADPS**2
    bad = run["failed"]
    ok = ~bad

    def keep(v: np.ndarray, weight: float = 1.0) -> np.ndarray:
        return np.where(ok, weight * np.nan_to_num(v), 0.0)

    return {"mse": keep(mse),
            "overshoot": keep(OVERSHOOT_WEIGHT * overshoot + OVERSHOOT_EXCESS_WEIGHT * excess),
            "tracking": keep(tracking), "gust": keep(gust), "oscillation": keep(oscillation),
            "saturation": keep(run["saturated"].mean(axis=0), SATURATION_WEIGHT),
            "unstable": np.where(bad, UNSTABLE_PENALTY, 0.0)}


_WORKER: Evaluator | None = None


def _init_worker(controller: str, loop: str, base, dt: float, cdt: float,
                 duration: float, chunk_size: int, fused: bool) -> None:
    """Worker process set-up: its own evaluator (and worlds); Ctrl-C is the parent's to handle."""
    global _WORKER
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER = Evaluator(controller, loop, base, physics_timestep_s=dt, control_timestep_s=cdt,
                        duration_s=duration, chunk_size=chunk_size, fused=fused)


def _worker_terms(X: np.ndarray) -> dict[str, np.ndarray]:
    return _WORKER.chunk_terms(X)


def _quantity(tr, quantity: np.ndarray) -> np.ndarray:
    """The stepped variable of each drone over time, (T, n)."""
    y = np.empty(tr.p_W.shape[:2])
    for q, col in (("z", 2), ("x", 0)):
        rows = quantity == q
        y[:, rows] = tr.p_W[:, rows, col]
    turned = np.flatnonzero((quantity == "roll") | (quantity == "yaw"))
    if turned.size:  # Euler angles of the attitude rows only
        q_WB = tr.q_WB[:, turned]
        rpy = euler_zyx(q_WB.reshape(-1, 4)).reshape(q_WB.shape[0], -1, 3)
        y[:, turned] = np.where(quantity[turned] == "roll", rpy[:, :, 0], rpy[:, :, 2])
    return y
