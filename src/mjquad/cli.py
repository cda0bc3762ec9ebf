"""`mjquad` command line: simulate, compare, fit-thrust, scenarios.

Exit codes: 0 the run completed; 2 bad input (one line on stderr naming file, key and value);
3 the run ended early (collision, crash, divergence, blocked); its outputs are still written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mjquad.io.figures import MissingDependencyError

EXIT_OK, EXIT_USAGE, EXIT_RUN_FAILED = 0, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        self.exit(EXIT_USAGE, f"mjquad: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mjquad", description="MuJoCo simulator for teams of OS4 quadrotors.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("simulate", help="run a scenario headless; write .rrd and metrics JSON")
    s.add_argument("--scenario", required=True, help="built-in name (see `mjquad scenarios`) "
                   "or path to a TOML file")
    s.add_argument("--controller", choices=("pid", "backstepping"),
                   help="override the scenario's [controller] type")
    s.add_argument("--gains", help="gain preset name or TOML file (overrides the scenario)")
    s.add_argument("--seed", type=int, help="override the scenario's seed")
    s.add_argument("--out", type=Path, help="rerun recording path (default runs/<name>.rrd)")
    s.add_argument("--metrics", type=Path, help="metrics JSON path (default runs/<name>.json)")
    s.add_argument("--no-record", action="store_true", help="skip the rerun recording")
    c = sub.add_parser("compare", help="run a scenario with several controllers; PNG + table")
    c.add_argument("--scenario", required=True, help="built-in name or TOML path")
    c.add_argument("--controllers", nargs="+", default=["pid", "backstepping"],
                   choices=("pid", "backstepping"))
    c.add_argument("--seed", type=int, help="override the scenario's seed")
    c.add_argument("--png", type=Path, help="figure path (default runs/compare_<name>.png)")
    c.add_argument("--metrics", type=Path, help="JSON with every run's metrics "
                   "(default runs/compare_<name>.json)")
    t = sub.add_parser("tune", help="tune gains: Nelder-Mead, then evolution (seed Table 4)")
    t.add_argument("--controller", choices=("pid", "backstepping"), required=True)
    t.add_argument("--loop", choices=("altitude", "attitude", "position", "all"),
                   default="all")
    t.add_argument("--budget", choices=("paper", "quick"), default="quick",
                   help="paper: 200 simplex evaluations, population 200, 800 generations")
    t.add_argument("--gains", default="default", help="preset or file to start from")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", type=Path, help="gain file to write "
                   "(default runs/<controller>_tuned_<loop>.toml)")
    f = sub.add_parser("fit-thrust", help="fit the thrust-RPM polynomial to Table 2")
    f.add_argument("--table", type=Path, help="CSV with columns rpm,thrust_n "
                   "(default: the seed's Table 2)")
    sub.add_parser("scenarios", help="list the built-in scenarios")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `mjquad` console script."""
    import os

    # mjquad never renders; without this dm_control probes GLFW and warns on headless machines.
    os.environ.setdefault("MUJOCO_GL", "disable")
    args = _parser().parse_args(argv)
    try:
        if args.command == "simulate":
            return _simulate(args)
        if args.command == "compare":
            return _compare(args)
        if args.command == "tune":
            return _tune(args)
        if args.command == "fit-thrust":
            return _fit_thrust(args)
        if args.command == "scenarios":
            return _scenarios()
    except (ValueError, FileNotFoundError, MissingDependencyError) as e:
        # ScenarioError, GainsError and FormationError are ValueErrors.
        print(f"mjquad: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return EXIT_USAGE
    return EXIT_USAGE


def _simulate(args: argparse.Namespace) -> int:
    from mjquad import sim
    from mjquad.io import metrics, scenario

    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed = {args.seed}: must be an integer >= 0")
    sc = scenario.load(args.scenario)
    controller = args.controller or sc.controller.type
    seed = sc.seed if args.seed is None else args.seed
    stem = f"{sc.name}_{controller}_seed{seed}"
    rrd = args.out or Path("runs") / f"{stem}.rrd"
    mjson = args.metrics or Path("runs") / f"{stem}.json"
    for path, flag in ((rrd, "--out"), (mjson, "--metrics")):
        if path.exists() and path.is_dir():
            raise ValueError(f"{flag} = {path}: is a directory, expected a file path")
    built = sim.build(sc, controller=args.controller, gains=args.gains, seed=seed)
    result = sim.execute(built, seed=seed)
    written = [_write(lambda: metrics.write_json(result.metrics, mjson), mjson)]
    if not args.no_record:
        from mjquad.io.recording import write_rrd

        written.append(_write(lambda: write_rrd(result, rrd), rrd))
    print(_summary(result))
    for path in written:
        print(f"wrote {path}")
    return EXIT_OK if result.status == "completed" else EXIT_RUN_FAILED


def _write(write, path: Path) -> Path:
    """Runs a writer; an unwritable path becomes a one-line error (exit 2)."""
    try:
        return write()
    except OSError as e:
        raise ValueError(f"cannot write {path}: {e.strerror or e}") from None


def _summary(result) -> str:
    m = result.metrics
    team = m["team"]
    lines = [
        f"scenario {result.scenario}  controller {result.controller}  seed {result.seed}  "
        f"drones {m['n_drones']}",
        f"status   {result.status}" + (f" ({result.message})" if result.message else ""),
        f"time     {m['sim_time_s']:.2f} s simulated in {m['wall_time_s']:.2f} s "
        f"({m['real_time_factor']:.1f}x real time, {m['physics_steps']} physics steps)",
    ]

    def fmt(v, unit=""):
        return "n/a" if v is None else f"{v:.3f}{unit}"

    lines.append(f"team     min separation {fmt(team['min_separation_m'], ' m')}, "
                 f"min obstacle clearance {fmt(team['min_obstacle_clearance_m'], ' m')}, "
                 f"collisions {team['collisions']}, mission complete {team['mission_complete']}")
    for d in m["drones"][:10]:
        a = d["altitude"]
        lines.append(
            f"drone {d['id']:<3} {d['role']:<8} tracking RMS {fmt(d['tracking_error_rms_m'], ' m')}"
            f"  altitude: rise {fmt(a['rise_time_s'], ' s')}, overshoot "
            f"{fmt(a['overshoot_pct'], ' %')}, settling {fmt(a['settling_time_s'], ' s')}")
    if len(m["drones"]) > 10:
        lines.append(f"... and {len(m['drones']) - 10} more drones in the metrics JSON")
    sat = m["counters"]
    if any(sat.values()):
        lines.append("saturation " + ", ".join(f"{k} {v}" for k, v in sat.items()))
    return "\n".join(lines)


def _compare(args: argparse.Namespace) -> int:
    from mjquad import sim
    from mjquad.io import figures, metrics, scenario

    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed = {args.seed}: must be an integer >= 0")
    sc = scenario.load(args.scenario)
    seed = sc.seed if args.seed is None else args.seed
    png = args.png or Path("runs") / f"compare_{sc.name}.png"
    mjson = args.metrics or Path("runs") / f"compare_{sc.name}.json"
    results = []
    for ctrl in args.controllers:
        built = sim.build(sc, controller=ctrl, seed=seed)
        results.append(sim.execute(built, seed=seed))
    print(f"{'controller':<14}{'status':<11}{'rise s':>8}{'overshoot %':>13}{'settling s':>12}"
          f"{'tracking RMS m':>16}")
    for r in results:
        d = r.metrics["drones"][0]
        a = d["altitude"]
        cells = [a["rise_time_s"], a["overshoot_pct"], a["settling_time_s"],
                 d["tracking_error_rms_m"]]
        shown = ["n/a" if v is None else f"{v:.3f}" for v in cells]
        print(f"{r.controller:<14}{r.status:<11}{shown[0]:>8}{shown[1]:>13}{shown[2]:>12}"
              f"{shown[3]:>16}")
    metrics.write_json({r.controller: r.metrics for r in results}, mjson)
    figures.step_responses(results, png)
    print(f"wrote {mjson}")
    print(f"wrote {png}")
    return EXIT_OK if all(r.status == "completed" for r in results) else EXIT_RUN_FAILED


def _tune(args: argparse.Namespace) -> int:
    import time

    from mjquad import tuning
    from mjquad.io import gains as gains_mod

    if args.seed < 0:
        raise ValueError(f"--seed = {args.seed}: must be an integer >= 0")
    base = gains_mod.load(args.controller, args.gains)
    out = args.out or Path("runs") / f"{args.controller}_tuned_{args.loop}.toml"
    if out.exists() and out.is_dir():
        raise ValueError(f"--out = {out}: is a directory, expected a file path")
    ev = tuning.Evaluator(args.controller, args.loop, base)
    before_metrics = ev.step_metrics(base)
    t0 = time.perf_counter()

    def progress(stage: str, k: int, best: float, median: float) -> None:
        total = tuning.BUDGETS[args.budget]["generations"]
        if stage == "simplex":
            print(f"simplex: {k} evaluations, cost {best:.4f}", flush=True)
            return
        filled = int(30 * k / total)
        print(f"\rgeneration {k:>4}/{total} [{'#' * filled}{'.' * (30 - filled)}] "
              f"best {best:.4f} median {median:.4f} ({time.perf_counter() - t0:.0f} s)",
              end="" if k < total else "\n", flush=True)

    res = tuning.tune(ev, budget=args.budget, seed=args.seed, progress=progress)
    wall = time.perf_counter() - t0
    if res.interrupted:
        print("\ninterrupted: keeping the best gains so far")
    after_metrics = ev.step_metrics(res.gains)
    print(f"{'':<10}{'cost':>9}{'mse':>9}{'overshoot':>11}{'unstable':>10}")
    for name, c, terms in (("before", res.before_cost, res.before_terms),
                           ("after", res.after_cost, res.after_terms)):
        print(f"{name:<10}{c:>9.4f}{terms['mse']:>9.4f}{terms['overshoot']:>11.4f}"
              f"{terms['unstable']:>10.1f}")
    for test in ev.tests:
        for name, m in (("before", before_metrics[test]), ("after", after_metrics[test])):
            def f(v):
                return "n/a" if v is None else f"{v:.3f}"
            print(f"{test:<9}{name:<7} rise {f(m['rise_time_s'])} s, overshoot "
                  f"{f(m['overshoot_pct'])} %, settling {f(m['settling_time_s'])} s, "
                  f"mse {f(m['mse'])}")
    rate = res.evaluations / wall if wall > 0 else float("nan")
    header = (f"Tuned by `mjquad tune --controller {args.controller} --loop {args.loop} "
              f"--budget {args.budget} --seed {args.seed}` from '{args.gains}'.\n"
              f"Cost {res.before_cost:.4f} -> {res.after_cost:.4f} (simplex "
              f"{res.simplex_cost:.4f}); {res.evaluations} evaluations, {res.generations} "
              f"generations in {wall:.0f} s ({rate:.0f} evaluations/s)"
              + (", interrupted." if res.interrupted else "."))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(gains_mod.dump(args.controller, res.gains, header))
    print(f"{res.evaluations} evaluations in {wall:.1f} s ({rate:.0f}/s)")
    print(f"wrote {out}")
    return EXIT_OK


def _fit_thrust(args: argparse.Namespace) -> int:
    import numpy as np

    from mjquad.physics import thrust
    from mjquad.resources import os4_model_path, thrust_table_path

    table = thrust.load_table(args.table or thrust_table_path())
    fit = thrust.fit(table)
    c = np.array(fit.coefficients)
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(os4_model_path()))
    mass = float(model.body("base").subtreemass[0])
    g = float(np.linalg.norm(model.opt.gravity))
    hover_t = mass * g / 4
    print(f"table        {table.source} ({table.speed_rpm.size} points)")
    print("model        T(w) = c2 w^2 + c3 w^3   [T in N, w in RPM], non-negative least squares")
    print(f"coefficients c2 = {c[2]:.8e} N/RPM^2, c3 = {c[3]:.8e} N/RPM^3")
    print(f"residual     RMS {fit.rms_residual_n:.4f} N, max {fit.max_residual_n:.4f} N")
    print(f"hover        m = {mass} kg, g = {g} m/s^2: T = {hover_t:.4f} N per rotor at "
          f"{float(thrust.invert(c, hover_t)):.1f} RPM")
    print(f"max          T({table.speed_rpm[-1]:.0f} RPM) = "
          f"{float(thrust.evaluate(c, table.speed_rpm[-1])):.4f} N")
    print(f'os4.xml      <numeric name="thrust_poly" data="0 0 {c[2]:.7e} {c[3]:.7e}"/>')
    return EXIT_OK


def _scenarios() -> int:
    from mjquad.io import scenario
    from mjquad.resources import scenario_dir

    for path in sorted(scenario_dir().glob("*.toml")):
        sc = scenario.load(path)
        print(f"{path.stem:<14} {sc.description}")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
