"""``mjquad sweep``: every combination of controllers x grid x seeds, as two tables.

Writes into ``--out DIR``: ``runs.parquet`` / ``runs.csv`` (one row per run, the columns of
:func:`mjquad.sweep.engine.row_of`) and ``summary.parquet`` / ``summary.csv`` (per group and
metric, :mod:`mjquad.sweep.stats`). The tables are rewritten atomically as runs finish (at
most once a second, and at the end), so an interrupt or a crash never loses a finished row.
Rerunning with the same DIR flies only the runs whose ``job_id`` the table lacks (a row
whose status is ``error``, a run that raised, is flown again). SIGINT / SIGTERM stop the
sweep: runs in flight end at their next control step and are dropped (a resumed sweep flies
them), finished rows are written, exit 130 / 143. Exit 0 when every run of the sweep
completed, 3 when one ended early or raised (its row says why), 2 for bad input.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: Statuses of a finished run that a resumed sweep keeps (an ``error`` row is flown again).
KEPT = ("completed", "collision", "crashed", "diverged", "blocked")
#: Minimum wall time between rewrites of the tables while runs finish, s.
FLUSH_PERIOD_S = 1.0


def add_parser(sub: Any, controllers: tuple[str, ...]) -> None:
    """Adds the ``sweep`` subcommand to ``mjquad``'s subparsers."""
    w = sub.add_parser("sweep", help="fly a scenario over seeds, controllers and a grid; "
                       "Parquet + CSV tables (process pool or Ray)")
    w.add_argument("--scenario", required=True, help="built-in name or TOML path")
    w.add_argument("--seeds", required=True, metavar="START:STOP",
                   help="seeds START..STOP-1 (0:20 is 20 seeds), or N, or a comma list")
    w.add_argument("--controllers", nargs="+", choices=controllers,
                   help="controllers flown (default: the scenario's)")
    w.add_argument("--gains", help="gain preset or file (default: the scenario's)")
    w.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scenario key for every run; VALUE is a TOML literal "
                   "(5.0, true, [1, 2], \"gusts\"); repeatable")
    w.add_argument("--grid", action="append", default=[], metavar="SECTION.KEY=V1,V2,...",
                   help="fly every value of a scenario key (TOML literals); repeatable: "
                   "the grids' product")
    w.add_argument("--workers", type=int, metavar="K",
                   help="processes flying runs (default 1; with --ray: the CPUs of the local "
                   "Ray instance, default all)")
    w.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="run on Ray: alone, a local instance bound to 127.0.0.1; with "
                   "HOST:6379, join that cluster (needs mjquad[ray])")
    w.add_argument("--record", action="store_true",
                   help="write each run's .rrd and Result .npz into DIR/runs/<job_id>/")
    w.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    w.add_argument("--quiet", action="store_true", help="no progress on stderr")
    w.add_argument("--progress-every", type=float, default=10.0, metavar="S",
                   help="wall seconds between progress lines when stderr is not a terminal")
    w.set_defaults(func=run)


def out_dir(path: Path) -> Path:
    """Creates the output folder ``path`` if needed; a one-line ``ValueError`` naming ``--out``
    when it is a file, cannot be created or refuses new files (a probe file is created in it
    and removed)."""
    try:
        if path.exists() and not path.is_dir():
            raise ValueError(f"--out = {path}: is a file, expected a folder")
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as e:
        raise ValueError(f"--out = {path}: cannot write there: {e.strerror or e}") from None
    return path


def run(args: argparse.Namespace) -> int:
    """The ``sweep`` subcommand (exit codes in the module docstring)."""
    from mjquad.io.interrupt import StopSignals
    from mjquad.sweep import engine, job, stats, table
    from mjquad.sweep.columns import fill_counts
    from mjquad.sweep.progress import SweepProgress

    with StopSignals() as signals:
        seeds = job.parse_seeds(args.seeds)
        sets = [job.parse_set(t) for t in args.set]
        grid = [job.parse_grid(t) for t in args.grid]
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers = {args.workers}: must be an integer >= 1")
        if not args.progress_every > 0:
            raise ValueError(f"--progress-every = {args.progress_every:g}: must be > 0")
        engine.headless()
        base = job.scenario_with(args.scenario, sets)
        controllers = args.controllers or [base.controller.type]
        jobs = job.grid_jobs(args.scenario, controllers, seeds, sets=sets, grid=grid,
                             gains=args.gains, record=args.record)
        for j in jobs:  # every combination checked before anything flies (exit 2)
            if j.seed == seeds[0]:
                job.materialise(j)
        if args.ray:
            from mjquad.sweep import ray_backend

            ray_backend.require()
            if args.ray != "local":
                ray_backend.reachable(args.ray)
        out = out_dir(args.out)
        old = table.read_rows(out, table.RUNS)
        by_id: dict[str, dict[str, Any]] = {r["job_id"]: r for r in old}
        kept = {i for i, r in by_id.items() if r.get("status") in KEPT}
        todo = [j for j in jobs if j.job_id not in kept]
        order = [j.job_id for j in jobs]
        where = f"Ray at {args.ray}" if args.ray else \
            f"{args.workers or 1} process{'es' if (args.workers or 1) > 1 else ''}"
        print(f"sweep {base.name}: {len(jobs)} runs ({len(controllers)} controller(s) x "
              f"{len(jobs) // len(controllers) // len(seeds)} grid point(s) x {len(seeds)} "
              f"seed(s)); {len(jobs) - len(todo)} already in {out / 'runs.parquet'}, "
              f"{len(todo)} to fly on {where}", flush=True)
        progress = SweepProgress(len(todo), quiet=args.quiet, every_s=args.progress_every)
        last = [-math.inf]  # the first finished row is written at once

        def flush() -> None:
            ids = [i for i in order if i in by_id] + [i for i in by_id if i not in set(order)]
            rows = [by_id[i] for i in ids]
            if not rows:
                return
            fill_counts(rows)
            table.write(rows, out, table.RUNS)
            table.write(stats.summarise(rows), out, table.SUMMARY)
            last[0] = time.monotonic()

        def on_row(row: dict[str, Any]) -> None:
            by_id[row["job_id"]] = row
            progress(row["status"])
            if time.monotonic() - last[0] >= FLUSH_PERIOD_S:
                flush()

        try:
            engine.run_jobs(todo, workers=args.workers if args.ray else args.workers or 1,
                            ray_address=args.ray, stop=signals.requested, on_row=on_row,
                            record_dir=out / "runs" if args.record else None)
        finally:
            progress.close()
            flush()
        mine = [by_id[i] for i in order if i in by_id]
        _report(mine, out, stats.group_columns(mine))
        if signals.requested():
            print(f"mjquad: interrupted by {signals.name} after {progress.done} of "
                  f"{len(todo)} runs; wrote the {len(by_id)} finished rows to "
                  f"{out / 'runs.parquet'} (rerun the command to resume)", file=sys.stderr,
                  flush=True)
            return signals.exit_code
    return 0 if all(r.get("status") == "completed" for r in mine) else 3


def _report(rows: list[dict[str, Any]], out: Path, by: list[str]) -> None:
    """One line per group: runs completed, and the statuses of the others."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(str(r.get(c)) for c in by), []).append(r)
    for key, members in groups.items():
        named = " ".join(f"{c}={v}" for c, v in zip(by, key, strict=True)
                         if v != "None" and c not in ("scenario", "controller"))
        done = sum(r.get("status") == "completed" for r in members)
        others = sorted({r.get("status") for r in members} - {"completed"})
        print(f"{key[0]:<12} {key[1]:<13} {named:<24} {done}/{len(members)} completed"
              + (f" ({', '.join(others)} in the others)" if others else ""))
    for name in ("runs", "summary"):
        for ext in ("parquet", "csv"):
            print(f"wrote {out / f'{name}.{ext}'}")
