"""``mjquad tune``: the paper's two-stage gain search (Nelder-Mead, then MATLAB's ``ga`` or
differential evolution) on one controller and test loop; writes the tuned gain file.

SIGINT / SIGTERM stop the search between evaluations: the best gains so far are written, exit
130 / 143 (0 when stopped by the budget). Bad input: one line on stderr, exit 2.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from mjquad import tuning
from mjquad.io.outputs import EXIT_OK, check_writable, interrupted, write_or_fail
from mjquad.io.scenario_check import check_seed


def add_parser(sub: Any, controllers: tuple[str, ...]) -> None:
    """Adds the ``tune`` subcommand to ``mjquad``'s subparsers."""
    from mjquad.tuning import BUDGETS, LOOP_TESTS

    t = sub.add_parser("tune", help="tune gains: Nelder-Mead, then evolution (seed Table 4)")
    t.add_argument("--controller", choices=controllers, required=True)
    t.add_argument("--loop", choices=tuple(LOOP_TESTS), default="mission",
                   help="tests to tune on: mission (take-offs from the floor and legs, as the "
                   "scenarios fly), or the seed's steps: altitude, attitude, position, all")
    t.add_argument("--budget", choices=tuple(BUDGETS), default="quick",
                   help="paper: 200 simplex evaluations, population 200, 800 generations")
    t.add_argument("--optimizer", choices=("ga", "de"), default="ga",
                   help="evolutionary stage: MATLAB's ga (default) or differential evolution")
    t.add_argument("--generations", type=int, metavar="N",
                   help="override the budget's number of generations")
    t.add_argument("--gains", default="default", help="preset or file to start from")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--workers", type=int, default=1, help="processes that fly each generation "
                   "(the result is the same for any number)")
    t.add_argument("--out", type=Path, help="gain file to write "
                   "(default runs/<controller>_tuned_<loop>.toml)")
    t.add_argument("--quiet", action="store_true", help="no progress output")
    t.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """The command's body (``mjquad.cli`` parses the arguments)."""
    from mjquad.io import gains as gains_mod
    from mjquad.io import summary
    from mjquad.io.interrupt import StopSignals

    with StopSignals() as signals:
        check_seed(args.seed, "--seed")
        base = gains_mod.load(args.controller, args.gains)
        out = args.out or Path("runs") / f"{args.controller}_tuned_{args.loop}.toml"
        check_writable(out, "--out")
        if args.workers < 1:
            raise ValueError(f"--workers = {args.workers}: must be an integer >= 1")
        if args.generations is not None and args.generations < 1:
            raise ValueError(f"--generations = {args.generations}: must be an integer >= 1")
        b = tuning.budget_of(args.budget, args.generations)
        ev = tuning.Evaluator(args.controller, args.loop, base, workers=args.workers)
        before_metrics = ev.step_metrics(base)
        t0 = time.perf_counter()

        def progress(stage: str, k: int, best: float, median: float) -> None:
            total = b["generations"]
            if stage == "simplex":
                print(f"simplex: {k} evaluations, cost {best:.4f}", flush=True)
                return
            filled = int(30 * k / total)
            print(f"\rgeneration {k:>4}/{total} [{'#' * filled}{'.' * (30 - filled)}] "
                  f"best {best:.4f} median {median:.4f} ({time.perf_counter() - t0:.0f} s)",
                  end="" if k < total else "\n", flush=True)

        print(f"tuning {args.controller} {args.loop} from '{args.gains}': budget {args.budget} "
              f"({b['simplex_evals']} simplex evaluations, population {b['population']}, "
              f"{b['generations']} generations, {args.optimizer}); Ctrl-C keeps the best gains "
              f"so far", flush=True)
        res = tuning.tune(ev, budget=b, seed=args.seed, optimizer=args.optimizer,
                          progress=None if args.quiet else progress, stop=signals.requested)
        ev.close()
        wall = time.perf_counter() - t0
        if res.interrupted:
            print("\ninterrupted: keeping the best gains so far")
        after_metrics = ev.step_metrics(res.gains)
        print(summary.tune_table(res, tuple(before_metrics), before_metrics, after_metrics))
        for name, terms in (("before", res.before_terms), ("after", res.after_terms)):
            print(f"{name} terms: " + ", ".join(f"{k} {v:.4f}" for k, v in terms.items()))
        if res.on_faces:
            print(f"on the search box's faces: {', '.join(res.on_faces)}")
        rate = res.evaluations / wall if wall > 0 else float("nan")
        gens = "" if args.generations is None else f" --generations {args.generations}"
        header = (f"Tuned by `mjquad tune --controller {args.controller} --loop {args.loop} "
                  f"--budget {args.budget}{gens} --optimizer {args.optimizer} --seed "
                  f"{args.seed} --workers {args.workers}` from '{args.gains}'.\n"
                  f"Cost {res.before_cost:.4f} -> {res.after_cost:.4f} (simplex "
                  f"{res.simplex_cost:.4f}); {res.evaluations} evaluations, {res.generations} "
                  f"generations in {wall:.0f} s ({rate:.0f} evaluations/s)"
                  + (", interrupted." if res.interrupted else "."))
        write_or_fail(lambda: out.write_text(gains_mod.dump(args.controller, res.gains, header)),
                      out)
        print(f"{res.evaluations} evaluations in {wall:.1f} s ({rate:.0f}/s)")
        print(f"wrote {out}")
        if res.interrupted:
            interrupted(signals, f"after {res.generations} generations ({res.evaluations} "
                         f"evaluations); wrote the best gains so far to {out}")
            return signals.exit_code or EXIT_OK
    return EXIT_OK
