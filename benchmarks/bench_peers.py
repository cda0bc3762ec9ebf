"""Peer benchmark: mjquad's real-time factor against RotorPy and crazyflow, measured in one run.

Usage:
    python benchmarks/bench_peers.py [--sizes 1 10 100] [--duration 10] [--repeats 1]
        [--peers rotorpy rotorpy-batched crazyflow crazyflow-fused] [--reinstall]
        [--dt 0.005] [--control-dt 0.01]

What it measures: simulated seconds per wall second (the real-time factor) of the same flight
in each simulator, at the same team sizes, for the same simulated time and at rates as close as
each allows, and the ratio mjquad / peer for each size (> 1: mjquad is faster); the same per
CPU second of the process (all its threads), which other work on a shared machine disturbs
less than the wall clock. The flight: every drone starts at rest at z = 0 and holds a setpoint
5 m above its start (mjquad's ``hover`` scenario: take-off step, then hover), under each
simulator's own standard controller. What each one flies (model, controller, rates,
integrator, vectorised or not) is printed under the table, with each run's final altitude
error and horizontal drift (did it fly?).

- mjquad flies in this process (``sim.build`` + ``sim.execute`` of the built-in ``hover``
  scenario with ``team.size = N``, 3 m spacing, recording off), after one unreported 1 s
  warm-up episode; its build is timed apart.
- Each peer flies in its own throwaway virtual environment under ``.peer-venvs/`` (git-ignored;
  made with ``python3.11 -m venv`` and ``pip install`` from the package index on first use,
  reused afterwards, rebuilt by ``--reinstall``), by a driver in ``benchmarks/peers/`` run as a
  subprocess, one subprocess per size. Setup time is reported apart; for crazyflow (JAX) the
  first, compiling control step is reported apart and left out of the timed loop.

  ``rotorpy``          ``pip install rotorpy==3.0.0``: one vehicle object per drone, lockstep.
  ``rotorpy-batched``  ``pip install torch==2.13.0 "rotorpy[batched]==3.0.0"``: RotorPy's torch
                       batch over the team. torch 2.13.0 is a CPU wheel on this machine's disk;
                       elsewhere pip takes PyPI's CUDA build (several GB).
  ``crazyflow``        ``pip install crazyflow==0.4.0``: JAX on the CPU, one world of N drones,
                       one jitted ``sim.step`` call per control period from a Python loop.
  ``crazyflow-fused``  the same venv and flight, the whole flight in one jitted call: its
                       ceiling, with nothing between control periods (no host-side guidance).

  The three venvs take about 3 GB of disk.

Runs are interleaved by size (mjquad, then each peer, for N = 1, then for N = 10, ...), so that
compared runs are close in time; ``--repeats K`` flies each run K times (the rounds interleaved
too) and keeps the fastest, the one least disturbed by other work on the machine. The load
average is printed at the start and the end: on a shared machine the absolute numbers are
noisy; the ratios of one run are what to compare. A peer that cannot be installed or run is
reported in one line, and the others go on. The sequential RotorPy at N = 100 dominates the
run time (about 3 minutes per run of 10 s simulated). Nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import mujoco
import numpy as np

from mjquad import sim
from mjquad.io import scenario

ROOT = Path(__file__).resolve().parents[1]
VENVS = ROOT / ".peer-venvs"
DRIVERS = Path(__file__).resolve().parent / "peers"
SPACING_M = 3.0


@dataclass(frozen=True)
class Peer:
    """A peer simulator: how to install it and which driver flies it.

    Attributes:
        name: The ``--peers`` name.
        label: The name printed in the table.
        installs: ``pip install`` argument lists, run in order in a fresh venv.
        driver: The driver script in ``benchmarks/peers/``.
        mode: The driver's ``--mode``, or None for its default.
        venv: The venv's folder name under ``.peer-venvs/`` (default: ``name``).
    """

    name: str
    label: str
    installs: tuple[tuple[str, ...], ...]
    driver: str
    mode: str | None = None
    venv: str = ""

    @property
    def folder(self) -> Path:
        """The peer's virtual environment."""
        return VENVS / (self.venv or self.name)


PEERS = {p.name: p for p in (
    Peer("rotorpy", "RotorPy", (("rotorpy==3.0.0",),), "rotorpy_driver.py", "sequential"),
    Peer("rotorpy-batched", "RotorPy batched",
         (("torch==2.13.0",), ("rotorpy[batched]==3.0.0",)), "rotorpy_driver.py", "batched"),
    Peer("crazyflow", "crazyflow", (("crazyflow==0.4.0",),), "crazyflow_driver.py", "loop"),
    Peer("crazyflow-fused", "crazyflow fused", (("crazyflow==0.4.0",),), "crazyflow_driver.py",
         "fused", venv="crazyflow"),
)}


def venv_python(peer: Peer, reinstall: bool) -> Path | str:
    """The peer venv's interpreter, making the venv first if needed; or why it cannot be had."""
    where = peer.folder
    python, marker, log = where / "bin" / "python", where / "installed.txt", where / "install.log"
    spec = "\n".join(" ".join(cmd) for cmd in peer.installs)
    if reinstall and where.exists():
        shutil.rmtree(where)
    if marker.exists() and marker.read_text() == spec and python.exists():
        return python
    base = shutil.which("python3.11")
    if base is None:
        return "python3.11 is not on PATH"
    if not python.exists():
        print(f"{peer.name}: making {where.relative_to(ROOT)}", file=sys.stderr)
        made = subprocess.run([base, "-m", "venv", str(where)], capture_output=True, text=True)
        if made.returncode:
            return f"python3.11 -m venv failed: {(made.stderr.strip() or '?').splitlines()[-1]}"
    where.mkdir(parents=True, exist_ok=True)
    for cmd in peer.installs:
        print(f"{peer.name}: pip install {' '.join(cmd)} (log: {log.relative_to(ROOT)})",
              file=sys.stderr)
        with log.open("a") as out:
            rc = subprocess.run([str(python), "-m", "pip", "install", *cmd], stdout=out,
                                stderr=subprocess.STDOUT).returncode
        if rc:
            return f"pip install {' '.join(cmd)} failed (exit {rc}); see {log.relative_to(ROOT)}"
    marker.write_text(spec)
    return python


def run_peer(peer: Peer, python: Path, n: int, args: argparse.Namespace,
             altitude_m: float) -> dict | str:
    """Flies the peer's driver once for ``n`` drones; its JSON result, or why it failed."""
    cmd = [str(python), str(DRIVERS / peer.driver), "--n", str(n), "--duration",
           str(args.duration), "--dt", str(args.dt), "--control-dt", str(args.control_dt),
           "--altitude", str(altitude_m)]
    if peer.mode:
        cmd += ["--mode", peer.mode]
    done = subprocess.run(cmd, capture_output=True, text=True)
    with (peer.folder / "run.log").open("a") as log:
        log.write(f"$ {' '.join(cmd)}\n{done.stderr}\n")
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("{")]
    if done.returncode or not lines:
        why = [ln for ln in done.stderr.splitlines() if ln.strip()] or ["no output"]
        return f"exit {done.returncode}: {why[-1].strip()}"
    return json.loads(lines[-1])


def run_mjquad(n: int, args: argparse.Namespace) -> dict:
    """Flies mjquad's ``hover`` scenario for a team of ``n`` in this process."""
    base = scenario.load("hover")
    sc = dataclasses.replace(
        base, duration_s=args.duration,
        team=dataclasses.replace(base.team, size=n, spacing_m=SPACING_M),
        physics=dataclasses.replace(base.physics, timestep_s=args.dt,
                                    control_timestep_s=args.control_dt))
    t0 = time.perf_counter()
    built = sim.build(sc)
    setup = time.perf_counter() - t0
    # CPU time of the stepping loop alone (what result.wall_time_s covers, not the metrics
    # computed after it): the first step's start to the last step's end.
    cpu: dict[str, float] = {}
    env_step = built.env.step

    def timed_step(action):
        cpu.setdefault("start", time.process_time())
        ts = env_step(action)
        cpu["end"] = time.process_time()
        return ts

    built.env.step = timed_step  # an instance attribute shadows the method
    result = sim.execute(built)
    if result.status != "completed":
        raise RuntimeError(f"mjquad hover N={n} ended {result.status}: {result.message}")
    p_end, p0 = result.trajectory.p_W[-1], result.initial_p_W
    ph = sc.physics
    return {
        "version": f"{metadata.version('mjquad')} (mujoco {mujoco.__version__})",
        "n": n, "sim_s": result.sim_time_s, "wall_s": result.wall_time_s,
        "rtf": result.sim_time_s / result.wall_time_s, "cpu_s": cpu["end"] - cpu["start"],
        "rtf_cpu": result.sim_time_s / (cpu["end"] - cpu["start"]), "setup_s": setup,
        "compile_s": None,
        "z_err_m": float(np.max(np.abs(p_end[:, 2] - sc.mission.altitude_m))),
        "xy_drift_m": float(np.max(np.hypot(*(p_end[:, :2] - p0[:, :2]).T))),
        "flies": (f"OS4 (models/os4.xml), {sc.controller.type} ({sc.controller.gains} gains), "
                  f"semi-implicit Euler {1 / ph.timestep_s:g} Hz, control and leader-follower "
                  f"guidance {1 / ph.control_timestep_s:g} Hz, motor lag, ground effect, body "
                  "drag, rotor inertia, per-step log, one MuJoCo world of N (controller "
                  "vectorised), composer Environment"),
    }


def keep(rows: dict, key: tuple[str, int], got: dict) -> None:
    """Keeps the faster of ``got`` and the run already kept under ``key``; reports it."""
    print(f"N={key[1]}: {key[0]} {got['rtf']:.3g} x real time", file=sys.stderr)
    if key not in rows or got["rtf"] > rows[key]["rtf"]:
        rows[key] = got


def table(sizes: list[int], names: list[str], rows: dict, failures: dict) -> str:
    """The markdown table of every run, and one note per simulator of what it flies."""
    out = ["| N | simulator | sim s / wall s | mjquad / peer | sim s / CPU s | mjquad / peer (CPU) "
           "| setup s | compile s | max abs(z - setpoint) at end, m | max xy drift, m |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    labels = {"mjquad": "mjquad"} | {k: p.label for k, p in PEERS.items()}
    for n in sizes:
        ref = rows.get(("mjquad", n))
        for name in names:
            r = rows.get((name, n))
            if r is None:
                out.append(f"| {n} | {labels[name]} | failed | | | | | | | |")
                continue
            ratio = "" if name == "mjquad" else f"{ref['rtf'] / r['rtf']:.2g}"
            ratio_cpu = "" if name == "mjquad" else f"{ref['rtf_cpu'] / r['rtf_cpu']:.2g}"
            comp = "" if r["compile_s"] is None else f"{r['compile_s']:.2f}"
            out.append(f"| {n} | {labels[name]} | {r['rtf']:.3g} | {ratio} | "
                       f"{r['rtf_cpu']:.3g} | {ratio_cpu} | {r['setup_s']:.2f} | {comp} | "
                       f"{r['z_err_m']:.2g} | {r['xy_drift_m']:.2g} |")
    out.append("")
    for name in names:
        got = [rows[(name, n)] for n in sizes if (name, n) in rows]
        if got:
            version = f" {got[0]['version']}"
            out.append(f"- {labels[name]}{version}: {got[0]['flies']}.")
    for (name, n), why in failures.items():
        out.append(f"- {labels[name]} N={n} failed: {why}")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100], help="team sizes")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--peers", nargs="+", choices=list(PEERS), default=list(PEERS))
    ap.add_argument("--reinstall", action="store_true", help="rebuild the peers' venvs")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each; the fastest is kept")
    base = scenario.load("hover").physics
    ap.add_argument("--dt", type=float, default=base.timestep_s, help="physics step, s")
    ap.add_argument("--control-dt", type=float, default=base.control_timestep_s,
                    help="control period, s")
    args = ap.parse_args()
    if min(args.sizes) < 1 or args.duration <= 0 or args.repeats < 1:
        ap.error(f"--sizes and --repeats must be >= 1 and --duration > 0, got {args.sizes}, "
                 f"{args.repeats}, {args.duration}")
    ratio = args.control_dt / args.dt
    if args.dt <= 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        ap.error(f"--control-dt {args.control_dt} must be a whole multiple of --dt {args.dt}")
    altitude = scenario.load("hover").mission.altitude_m
    pythons: dict[str, Path] = {}
    rebuilt: set[Path] = set()  # a venv shared by two peers is rebuilt once
    for name in args.peers:
        peer = PEERS[name]
        got = venv_python(peer, args.reinstall and peer.folder not in rebuilt)
        rebuilt.add(peer.folder)
        if isinstance(got, str):
            print(f"{name}: skipped, cannot install: {got}", file=sys.stderr)
        else:
            pythons[name] = got
    load0 = os.getloadavg()
    t_start = time.perf_counter()
    rows: dict[tuple[str, int], dict] = {}
    failures: dict[tuple[str, int], str] = {}
    # Warm-up, not reported: the first episode in a process pays one-time costs (lazy imports,
    # first calls), as a peer's subprocess pays its imports before its timer starts.
    run_mjquad(1, argparse.Namespace(**(vars(args) | {"duration": 1.0})))
    for n in args.sizes:
        for _ in range(args.repeats):
            keep(rows, ("mjquad", n), run_mjquad(n, args))
            for name, python in pythons.items():
                if (name, n) in failures:
                    continue
                got = run_peer(PEERS[name], python, n, args, altitude)
                if isinstance(got, str):
                    failures[(name, n)] = got
                    print(f"N={n}: {name} failed: {got}", file=sys.stderr)
                else:
                    keep(rows, (name, n), got)
    load1 = os.getloadavg()
    print(f"hover: take off from rest, hold {altitude:g} m above the start; "
          f"{args.duration:g} s simulated per run; sizes {args.sizes}; fastest of "
          f"{args.repeats} run(s) each; "
          f"{time.perf_counter() - t_start:.0f} s for all runs; {os.cpu_count()} cores, "
          f"load average {load0[0]:.2f} at the start, {load1[0]:.2f} at the end "
          "(absolute numbers are noisy on a shared machine; compare the ratios)")
    print(table(args.sizes, ["mjquad", *pythons], rows, failures))


if __name__ == "__main__":
    main()
