"""Flying a sweep's jobs: in this process, on a local process pool, or on Ray.

Each job is materialised on the driver (:func:`mjquad.sweep.job.materialise`: scenario with
overrides and gain file, validated, as plain data), flown by a worker exactly as
``mjquad simulate`` flies a run (a streamed :func:`mjquad.sim.execute`, the same metrics)
and comes back as one flat row (:func:`row_of`); a recording, when asked for, comes back as
file contents, so a Ray node needs no shared file system. A run that fails, whether it
diverged or raised, is a row with its status and message, never an exception out of the engine.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import signal
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from mjquad.io.result import Result
from mjquad.sweep.columns import flatten
from mjquad.sweep.job import Job, Payload, materialise

Row = dict[str, Any]
#: A worker's answer: the row and, for a recorded job, {file name: bytes}.
Answer = tuple[Row, dict[str, bytes]]
#: Status of a job that raised (in the worker or while being materialised).
ERROR = "error"
#: Files a recorded job writes into ``<record_dir>/<job_id>/``.
RRD_NAME, RESULT_NAME = "run.rrd", "result.npz"

StopFn = Callable[[], object]
ProgressFn = Callable[[int, int], None]  # (runs finished, runs in all)
RowFn = Callable[[Row], None]

#: The world this process flew last, kept for its next job: (key, Built). A job that differs
#: from it only in its seed flies it again (:func:`mjquad.sim.reseed`) instead of building.
_world: tuple[tuple, Any] | None = None


def headless() -> None:
    """mjquad never renders here: without this dm_control probes GLFW and warns on
    headless machines (set before the first import of dm_control; an explicit value wins)."""
    os.environ.setdefault("MUJOCO_GL", "disable")


def base_row(job: Job, scenario: str | None = None) -> Row:
    """The columns that name a run: ``job_id``, ``scenario``, ``controller``, ``seed``,
    ``gains`` and one column per override key (arrays and tables as JSON text)."""
    row: Row = {"job_id": job.job_id, "scenario": scenario or job.scenario,
                "controller": job.controller, "seed": job.seed, "gains": job.gains}
    for k, v in job.overrides:
        row[k] = json.dumps(v, sort_keys=True) if isinstance(v, list | dict) else v
    return row


def row_of(job: Job, result: Result, wall_time_s: float) -> Row:
    """One flat row: naming columns, ``status``, ``message``, ``wall_time_s`` (the job's
    wall time, build and flight, s), then the ``metric.*`` columns."""
    return {**base_row(job, result.scenario), "status": result.status,
            "message": result.message, "wall_time_s": wall_time_s,
            **flatten(result.metrics)}


def error_row(job: Job, err: BaseException, wall_time_s: float = 0.0) -> Row:
    """The row of a job that raised: status ``error``, the exception's first line."""
    text = str(err).splitlines()[0] if str(err) else ""
    return {**base_row(job), "status": ERROR, "message": f"{type(err).__name__}: {text}",
            "wall_time_s": wall_time_s}


def forget_world() -> None:
    """Drops the world kept for the next job (the next job builds its own)."""
    global _world
    _world = None


def fly(payload: Payload, *, rrd_path: Path | None = None,
        stop: StopFn | None = None) -> Result:
    """Flies a payload as ``mjquad simulate`` does; returns the Result (metrics attached).

    The world is built for the payload, or the one this process flew last is flown again
    when only the seed differs (the same numbers: tests/test_sweep.py); a flight that raises
    drops it."""
    from mjquad import sim
    from mjquad.io.stream import StreamConfig

    global _world
    job = payload.job
    key = (json.dumps(payload.document, sort_keys=True), payload.source, payload.default_name,
           job.controller, payload.gains_text)
    if _world is not None and _world[0] == key:  # only the seed differs: fly the same world
        built = sim.reseed(_world[1], job.seed)
    else:
        _world = None
        sc = payload.scenario()
        with tempfile.TemporaryDirectory(prefix="mjquad-sweep-") as tmp:
            gains = Path(tmp) / Path(payload.gains_source).name
            gains.write_text(payload.gains_text, encoding="utf-8")
            built = sim.build(sc, controller=job.controller, gains=str(gains), seed=job.seed)
    _world = None  # kept again only if this flight returns
    cfg = StreamConfig(rrd_path=rrd_path, rate_hz=built.scenario.physics.record_rate_hz)
    result = sim.execute(built, stream=cfg, stop=stop)
    built.task.log = None  # the kept world does not keep this run's samples alive
    _world = (key, built)
    return result


def work(payload: Payload, stop: StopFn | None = None) -> Answer:
    """A worker's task: flies the payload and returns its row (and recording, if asked for).
    Never raises for a failed run: an exception becomes an ``error`` row."""
    from mjquad.io import result as result_mod

    headless()
    job, t0 = payload.job, time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="mjquad-sweep-") as tmp:
            rrd = Path(tmp) / RRD_NAME if job.record else None
            result = fly(payload, rrd_path=rrd, stop=stop)
            files: dict[str, bytes] = {}
            if job.record:
                npz = result_mod.save(result, Path(tmp) / RESULT_NAME)
                files = {RRD_NAME: rrd.read_bytes(), RESULT_NAME: npz.read_bytes()}
        return row_of(job, result, time.perf_counter() - t0), files
    except Exception as e:  # noqa: BLE001 - a failed run is a row, never a lost sweep
        return error_row(job, e, time.perf_counter() - t0), {}


def save_files(job: Job, files: dict[str, bytes], record_dir: Path | None) -> None:
    """Writes a recorded job's files into ``<record_dir>/<job_id>/`` (default ``runs/``)."""
    if not files:
        return
    out = Path("runs" if record_dir is None else record_dir) / job.job_id
    out.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        tmp = out / f".{name}.tmp"
        tmp.write_bytes(data)
        tmp.replace(out / name)


def run_job(job: Job, *, record_dir: Path | None = None) -> Row:
    """Flies one job in this process and returns its row (see :func:`row_of`); a recorded
    job's files go to ``<record_dir>/<job_id>/``. Never raises for a failed run."""
    headless()
    try:
        payload = materialise(job)
    except Exception as e:  # noqa: BLE001
        return error_row(job, e)
    row, files = work(payload)
    save_files(job, files, record_dir)
    return row


def run_result(job: Job) -> Result:
    """Flies one job in this process and keeps its Result (metrics attached; for figures).

    Raises:
        ScenarioError, GainsError: for an invalid scenario, override or gain file.
    """
    headless()
    return fly(materialise(job))


def is_interrupted(row: Row) -> bool:
    """Whether a row is of a run a stop request cut short (not a finished run)."""
    return row.get("status") == "interrupted"


def run_jobs(jobs: Sequence[Job], *, workers: int | None = 1, ray_address: str | None = None,
             progress: ProgressFn | None = None, stop: StopFn | None = None,
             on_row: RowFn | None = None, record_dir: Path | None = None) -> list[Row]:
    """Flies every job and returns their rows in job order, whatever the worker count.

    Args:
        jobs: The jobs.
        workers: Processes of the local pool (1: this process; None: one per CPU); with
            ``ray_address="local"``, the CPUs of the local Ray instance.
        ray_address: None for the local pool; ``"local"`` starts a Ray instance bound to
            127.0.0.1; ``HOST:PORT`` (or ``ray://...``) joins that cluster.
        progress: Called with (finished, total) after each run.
        stop: Polled between runs; a truthy value ends the sweep: pending jobs are dropped,
            runs in flight are stopped at their next control step (or cancelled on Ray) and
            their rows are dropped, so a resumed sweep flies them again.
        on_row: Called with each finished row as it arrives (in completion order).
        record_dir: Where recorded jobs write ``<job_id>/run.rrd`` and ``result.npz``.

    Returns:
        The rows of the finished jobs, in job order (all of them unless stopped).

    Raises:
        ScenarioError, GainsError, ValueError: a job is invalid (checked before any flies).
        MissingDependencyError: ``ray_address`` is given and Ray is not installed.
    """
    headless()
    payloads = [materialise(j) for j in jobs]
    rows: dict[int, Row] = {}
    stop = stop or (lambda: False)

    def done(i: int, answer: Answer) -> None:
        row, files = answer
        if is_interrupted(row) or (stop() and row.get("status") == ERROR):
            return
        save_files(jobs[i], files, record_dir)
        rows[i] = row
        if on_row is not None:
            on_row(row)
        if progress is not None:
            progress(len(rows), len(jobs))

    if ray_address is not None:
        from mjquad.sweep import ray_backend

        ray_backend.run(payloads, address=ray_address, workers=workers, stop=stop, done=done)
    elif (workers or os.cpu_count() or 1) <= 1 or len(payloads) <= 1:
        for i, p in enumerate(payloads):
            if stop():
                break
            done(i, work(p, stop=stop))
    else:
        _pool(payloads, workers or os.cpu_count() or 1, stop, done)
    return [rows[i] for i in sorted(rows)]


_WORKER_STOP: Any = None


def _init_worker(event: Any) -> None:
    """Pool worker start: Ctrl-C goes to the driver (which stops the sweep), not here."""
    global _WORKER_STOP
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER_STOP = event


def _pool_work(payload: Payload) -> Answer:
    event = _WORKER_STOP
    if event is not None and event.is_set():  # queued before the stop: not flown
        return {**base_row(payload.job), "status": "interrupted", "message": ""}, {}
    return work(payload, stop=None if event is None else event.is_set)


def _pool(payloads: list[Payload], workers: int, stop: StopFn,
          done: Callable[[int, Answer], None]) -> None:
    """One pool task per run (spawn context: no state forked from the driver)."""
    ctx = multiprocessing.get_context("spawn")
    event = ctx.Event()
    with ProcessPoolExecutor(min(workers, len(payloads)), mp_context=ctx,
                             initializer=_init_worker, initargs=(event,)) as pool:
        futures = {pool.submit(_pool_work, p): i for i, p in enumerate(payloads)}
        pending = set(futures)
        try:
            while pending:
                if stop():
                    event.set()
                    for f in pending:
                        f.cancel()
                    break
                finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                for f in sorted(finished, key=futures.__getitem__):
                    i = futures[f]
                    try:
                        answer = f.result()
                    except Exception as e:  # noqa: BLE001 - a worker died (BrokenProcessPool)
                        answer = error_row(payloads[i].job, e), {}
                    done(i, answer)
        finally:
            event.set()
            with contextlib.suppress(Exception):
                pool.shutdown(wait=True, cancel_futures=True)
