"""`mjquad` command line: simulate, compare, tune, fit-thrust, sweep, render, report, scenarios
(tune, sweep and report parse and run in their own packages' `command` modules).

Exit codes: 0 the run completed; 2 bad input (one line on stderr naming file, key and value;
also a missing optional package or, for `render`, no OpenGL backend);
3 the run ended early (collision, crash, divergence, blocked); its outputs are still written;
130 / 143 stopped by SIGINT (Ctrl-C) / SIGTERM at the next control step (or between tuning
evaluations), with one line on stderr; what was done so far is written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mjquad.io.figures import MissingDependencyError
from mjquad.io.outputs import (
    EXIT_OK,
    EXIT_RUN_FAILED,
    EXIT_USAGE,
    check_writable,
    interrupted,
    write_or_fail,
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        self.exit(EXIT_USAGE, f"mjquad: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    from mjquad.control.registry import CONTROLLERS

    controllers = tuple(CONTROLLERS)
    p = _Parser(prog="mjquad", description="MuJoCo simulator for teams of OS4 quadrotors.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("simulate", help="run a scenario headless; write .rrd and metrics JSON")
    s.add_argument("--scenario", required=True, help="built-in name (see `mjquad scenarios`) "
                   "or path to a TOML file")
    s.add_argument("--controller", choices=controllers,
                   help="override the scenario's [controller] type")
    s.add_argument("--gains", help="gain preset name or TOML file (overrides the scenario)")
    s.add_argument("--seed", type=int, help="override the scenario's seed")
    s.add_argument("--out", type=Path, help="rerun recording path (default runs/<name>.rrd)")
    s.add_argument("--metrics", type=Path, help="metrics JSON path (default runs/<name>.json)")
    s.add_argument("--no-record", action="store_true", help="skip the rerun recording")
    s.add_argument("--result", type=Path, help="saved run (.npz) for `mjquad render` and "
                   "later analysis (default runs/<name>.npz)")
    s.add_argument("--record-rate", type=float, metavar="HZ",
                   help="recording rate of poses and time series (default: the scenario's "
                   "[physics] record_rate_hz, 25 Hz); events are exact")
    _progress_flags(s)
    s.set_defaults(func=_simulate)
    c = sub.add_parser("compare", help="run a scenario with several controllers; PNG + table")
    c.add_argument("--scenario", required=True, help="built-in name or TOML path")
    c.add_argument("--controllers", nargs="+", default=list(controllers), choices=controllers)
    c.add_argument("--seed", type=int, help="override the scenario's seed")
    c.add_argument("--png", type=Path, help="figure path (default runs/compare_<name>.png)")
    c.add_argument("--metrics", type=Path, help="JSON with every run's metrics "
                   "(default runs/compare_<name>.json)")
    _progress_flags(c)
    c.set_defaults(func=_compare)
    from mjquad.tuning.command import add_parser as add_tune

    add_tune(sub, controllers)
    f = sub.add_parser("fit-thrust", help="fit the thrust-RPM polynomial to Table 2")
    f.add_argument("--table", type=Path, help="CSV with columns rpm,thrust_n "
                   "(default: the seed's Table 2)")
    f.set_defaults(func=_fit_thrust)
    from mjquad.sweep.command import add_parser as add_sweep

    add_sweep(sub, controllers)
    _render_parser(sub)
    _report_parser(sub)
    sub.add_parser("scenarios", help="list the built-in scenarios").set_defaults(
        func=_scenarios)
    return p


def _report_parser(sub) -> None:
    r = sub.add_parser("report", help="reproduce the paper's results with statistics: "
                       "figures, tables, verdicts, recording (DIR/report.md)")
    r.add_argument("--out", type=Path, required=True, help="output folder")
    r.add_argument("--seeds", type=int, help="seeds per scenario (default 20; --quick 2)")
    r.add_argument("--quick", action="store_true", help="shortened flights: tests the "
                   "pipeline in about a minute (its verdicts are not the reproduction)")
    r.add_argument("--workers", type=int, help="processes (default: one per CPU)")
    r.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    r.set_defaults(func=_report)


def _report(args: argparse.Namespace) -> int:
    from mjquad.report.command import run

    return run(args)


def _render_parser(sub) -> None:
    from mjquad.io.video import CAMERAS

    r = sub.add_parser("render", help="render a saved run (.npz) to an MP4 or GIF video "
                       "(MuJoCo offscreen, headless through EGL)")
    r.add_argument("run", type=Path, help="saved run, e.g. runs/<name>.npz from `simulate`")
    r.add_argument("--out", type=Path, required=True, help="video file: .mp4 or .gif")
    r.add_argument("--camera", choices=CAMERAS, default="chase")
    r.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    r.add_argument("--width", type=int, default=640, help="pixels (default 640)")
    r.add_argument("--height", type=int, default=480, help="pixels (default 480)")
    r.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per video second (default 1)")
    r.add_argument("--start", type=float, metavar="S", help="first simulated time shown")
    r.add_argument("--end", type=float, metavar="S", help="last simulated time shown")
    r.set_defaults(func=_render)


def _progress_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    p.add_argument("--progress-every", type=float, default=10.0, metavar="S",
                   help="wall seconds between progress lines when stderr is not a terminal "
                   "(default 10)")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `mjquad` console script (and of ``python -m mjquad``)."""
    import os

    # Without this dm_control probes GLFW and warns on headless machines; `mjquad render` makes
    # its own context and is told the user had not chosen a backend.
    if "MUJOCO_GL" not in os.environ:
        os.environ["MUJOCO_GL"], os.environ["MJQUAD_GL_DEFAULTED"] = "disable", "1"
    args = _parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, MissingDependencyError) as e:
        # ScenarioError, GainsError and FormationError are ValueErrors.
        print(f"mjquad: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # the reader of stdout went away (`| head`): end quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13  # (as a shell reports SIGPIPE)
    except OSError as e:  # a file the user named that cannot be read or written
        where = f"{e.filename}: " if e.filename else ""
        print(f"mjquad: error: {where}{e.strerror or e}", file=sys.stderr)
        return EXIT_USAGE


def _simulate(args: argparse.Namespace) -> int:
    from mjquad import sim
    from mjquad.io import metrics, scenario, summary
    from mjquad.io import result as result_io
    from mjquad.io.interrupt import StopSignals
    from mjquad.io.stream import StreamConfig

    with StopSignals() as signals:
        _check_seed(args.seed)
        sc = scenario.load(args.scenario, check_gains=args.gains is None)
        controller = args.controller or sc.controller.type
        _check_scenario_gains(sc, controller, "" if controller == sc.controller.type else
                              f"flown by --controller {controller}", args.gains)
        seed = sc.seed if args.seed is None else args.seed
        stem = f"{sc.name}_{controller}_seed{seed}"
        rrd = args.out or Path("runs") / f"{stem}.rrd"
        mjson = args.metrics or Path("runs") / f"{stem}.json"
        saved = args.result or Path("runs") / f"{stem}.npz"
        if saved.suffix != ".npz":  # what result.save writes
            saved = saved.with_name(saved.name + ".npz")
        if args.no_record:
            given = [f for f, v in (("--out", args.out), ("--record-rate", args.record_rate))
                     if v is not None]
            if given:
                raise ValueError(f"{' and '.join(given)} given with --no-record: nothing is "
                                 "recorded (drop one or the other)")
        rate = _record_rate(args.record_rate, sc)
        _check_outputs({"--metrics": mjson, "--result": saved,
                        **({} if args.no_record else {"--out": rrd})}, sc.source)
        progress = _progress(args, sc.duration_s)
        built = sim.build(sc, controller=args.controller, gains=args.gains, seed=seed)
        cfg = StreamConfig(rrd_path=None if args.no_record else rrd, rate_hz=rate)
        try:
            result = sim.execute(built, stream=cfg, stop=signals.reason, progress=progress)
        finally:
            progress.close()
        written = [write_or_fail(lambda: metrics.write_json(result.metrics, mjson), mjson),
                   write_or_fail(lambda: result_io.save(result, saved), saved)]
        if not args.no_record:
            written.append(rrd)
        print(summary.run_summary(result))
        for path in written:
            print(f"wrote {path}")
        if result.status == "interrupted":
            interrupted(signals, f"at t = {result.sim_time_s:.2f} s of {sc.duration_s:g} s "
                         f"simulated; wrote {', '.join(map(str, written))}")
            return signals.exit_code
    return EXIT_OK if result.status == "completed" else EXIT_RUN_FAILED


def _render(args: argparse.Namespace) -> int:
    from mjquad.io import video

    check_writable(args.out, "--out")
    print(video.render_file(args.run, args.out, camera=args.camera, fps=args.fps,
                            width=args.width, height=args.height, speed=args.speed,
                            start_s=args.start, end_s=args.end))
    return EXIT_OK


def _record_rate(flag: float | None, sc) -> float:
    """The recording rate from ``--record-rate`` or the scenario, checked against control."""
    if flag is None:
        return sc.physics.record_rate_hz
    control_hz = 1.0 / sc.physics.control_timestep_s
    if not 0 < flag <= control_hz * (1 + 1e-9):
        raise ValueError(f"--record-rate = {flag:g}: must be > 0 and <= the control rate "
                         f"{control_hz:g} Hz")
    return flag


def _progress(args: argparse.Namespace, total_s: float):
    from mjquad.io.progress import Progress

    if not args.progress_every > 0:
        raise ValueError(f"--progress-every = {args.progress_every:g}: must be > 0")
    return Progress(total_s, quiet=args.quiet, every_s=args.progress_every)


def _check_seed(seed: int | None) -> None:
    """``--seed`` within the range the environment's random state takes (exit 2)."""
    from mjquad.io.scenario_check import check_seed

    if seed is not None:
        check_seed(seed, "--seed")


def _check_outputs(outputs: dict[str, Path], source: str) -> None:
    """Every output writable, no two the same file, none the scenario file (exit 2)."""
    seen = {Path(source).resolve(): "the scenario file"}
    for flag, path in outputs.items():
        check_writable(path, flag)
        where = path.resolve()
        if where in seen:
            raise ValueError(f"{flag} = {path}: is also {seen[where]}; give each its own path")
        seen[where] = f"the {flag} file"


def _compare(args: argparse.Namespace) -> int:
    from mjquad import sim
    from mjquad.io import figures, metrics, scenario, summary
    from mjquad.io.interrupt import StopSignals
    from mjquad.io.stream import StreamConfig

    with StopSignals() as signals:
        _check_seed(args.seed)
        if len(set(args.controllers)) < len(args.controllers):
            raise ValueError(f"--controllers {' '.join(args.controllers)}: one is given twice")
        sc = scenario.load(args.scenario)
        seed = sc.seed if args.seed is None else args.seed
        png = args.png or Path("runs") / f"compare_{sc.name}.png"
        mjson = args.metrics or Path("runs") / f"compare_{sc.name}.json"
        _check_outputs({"--metrics": mjson, "--png": png}, sc.source)
        _compare_checks(sc, args.controllers, png)
        results = []
        for ctrl in args.controllers:
            progress = _progress(args, sc.duration_s)
            built = sim.build(sc, controller=ctrl, seed=seed)
            try:
                results.append(sim.execute(built, stream=StreamConfig(), stop=signals.reason,
                                           progress=progress))
            finally:
                progress.close()
            if signals.requested():
                break
        print(summary.compare_table(results))
        write_or_fail(lambda: metrics.write_json({r.controller: r.metrics for r in results},
                                                 mjson), mjson)
        figures.step_responses(results, png)
        print(f"wrote {mjson}")
        print(f"wrote {png}")
        if signals.requested():
            interrupted(signals, f"during the {results[-1].controller} run; wrote {mjson}, "
                         f"{png}")
            return signals.exit_code
    return EXIT_OK if all(r.status == "completed" for r in results) else EXIT_RUN_FAILED


def _compare_checks(sc, controllers: list[str], png: Path) -> None:
    """Before the first flight: every controller's gains and the figure's format (exit 2)."""

    try:
        from matplotlib.backend_bases import FigureCanvasBase
    except ImportError:
        raise MissingDependencyError('figures need matplotlib: pip install "mjquad[figures]"') \
            from None

    for ctrl in controllers:
        _check_scenario_gains(sc, ctrl, "flown by each of --controllers")
    formats = FigureCanvasBase.get_supported_filetypes()
    if png.suffix and png.suffix[1:].lower() not in formats:
        raise ValueError(f"--png = {png}: unknown figure format {png.suffix!r} (one of "
                         f"{', '.join('.' + f for f in sorted(formats))})")


def _check_scenario_gains(sc, controller: str, why: str, flag: str | None = None) -> None:
    """The gains flown, ``--gains`` (``flag``) or else the scenario's ``[controller] gains``,
    load for ``controller`` (exit 2 naming the flag, or the file and key)."""
    from mjquad.io import gains as gains_mod

    try:
        gains_mod.load(controller, flag or sc.controller.gains)
    except gains_mod.GainsError as e:
        where = (f"--gains = {flag!r}" if flag else
                 f"{sc.source}: controller.gains = {sc.controller.gains!r}")
        raise ValueError(f"{where}: {e}" + (f" ({why})" if why else "")) from None


def _fit_thrust(args: argparse.Namespace) -> int:
    import mujoco
    import numpy as np

    from mjquad.physics import thrust
    from mjquad.resources import os4_model_path, thrust_table_path

    table = thrust.load_table(args.table or thrust_table_path())
    model = mujoco.MjModel.from_xml_path(str(os4_model_path()))
    mass = float(model.body("base").subtreemass[0])
    g = float(np.linalg.norm(model.opt.gravity))
    hover_t = mass * g / 4
    chosen, fits = thrust.choose(table, hover_t)
    rows = thrust.flown_rows(table, hover_t)
    w_interp = thrust.interpolated_speed_rpm(table, hover_t)
    print(f"table        {table.source} ({table.speed_rpm.size} points)")
    print("model        T(w) = c2 w^2 + c3 w^3   [T in N, w in RPM], non-negative least squares")
    print(f"hover        m = {mass} kg, g = {g} m/s^2: T = {hover_t:.4f} N per rotor; "
          f"Table 2 interpolated: {w_interp:.1f} RPM")
    print(f"flown range  T within x{thrust.FLOWN_THRUST_FACTOR:g} of hover: rows at "
          + ", ".join(f"{w:.0f}" for w in table.speed_rpm[rows]) + " RPM")
    for f in fits:
        c = np.array(f.coefficients)
        rel = f.relative_error(table)
        near = rows[np.argmin(np.abs(table.thrust_n[rows] - hover_t))]
        mark = "  <- chosen (smallest flown-range relative error)" if f is chosen else ""
        print(f"\n{f.weighting} weighting{mark}")
        print(f"  coefficients c2 = {c[2]:.8e} N/RPM^2, c3 = {c[3]:.8e} N/RPM^3")
        print(f"  residual     RMS {f.rms_residual_n:.4f} N, max {f.max_residual_n:.4f} N; "
              f"relative max {100 * f.max_relative_error:.2f} % over the table, "
              f"{100 * thrust.flown_error(f, table, hover_t):.2f} % over the flown range")
        print(f"  at hover     {float(thrust.invert(c, hover_t)):.1f} RPM "
              f"({float(thrust.invert(c, hover_t)) - w_interp:+.1f} vs Table 2); "
              f"{100 * rel[near]:+.2f} % at {table.speed_rpm[near]:.0f} RPM")
        print(f"  max          T({table.speed_rpm[-1]:.0f} RPM) = "
              f"{float(thrust.evaluate(c, table.speed_rpm[-1])):.4f} N")
    c = np.array(chosen.coefficients)
    print(f'\nos4.xml      <numeric name="thrust_poly" data="0 0 {c[2]:.7e} {c[3]:.7e}"/>')
    return EXIT_OK


def _scenarios(args: argparse.Namespace) -> int:
    from mjquad.io import scenario
    from mjquad.resources import scenario_dir

    for path in sorted(scenario_dir().glob("*.toml")):
        sc = scenario.load(path)
        print(f"{path.stem:<14} {sc.description}")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
