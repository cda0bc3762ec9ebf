"""Peak resident memory and time of a long, large streamed run, with and without recording.

Each case is one fresh `mjquad simulate` process (so its peak RSS is its own, read from
``wait4``): a 10 m box of N drones flying a straight path at 2 m/s, physics at ``--dt``, control at
100 Hz, for ``--duration`` simulated seconds. The issue's targets, for 100 drones and 600 s:
peak RSS <= 2 GB with recording on, and the run with recording <= 1.3 x the time without.

"loop" is the stepping loop's wall time from the metrics JSON (what recording slows down);
"CPU" is user + system time of the whole process (less sensitive to other load on the
machine than wall time).

Usage:
    python benchmarks/bench_memory.py [--drones 100] [--duration 600] [--dt 0.002]
        [--rate 25] [--repeat 1]

Nothing here asserts; measured numbers belong in the README.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SCENARIO = """name = "bench_memory"
duration_s = {duration}
[physics]
timestep_s = {dt}
control_timestep_s = 0.01
record_rate_hz = {rate}
[team]
size = {drones}
formation = "box"
spacing_m = 10.0
[mission]
altitude_m = 10.0
speed_mps = 2.0
waypoints_m = [[{leg}, 0.0]]
depart_s = 8.0
"""


def run_case(scenario: Path, out: Path, record: bool) -> dict:
    """One `mjquad simulate` process; its peak RSS, times and outputs."""
    mjson, rrd = out / "m.json", out / "r.rrd"
    args = [sys.executable, "-m", "mjquad.cli", "simulate", "--scenario", str(scenario),
            "--metrics", str(mjson), "--out", str(rrd), "--quiet"]
    if not record:
        args.append("--no-record")
    env = dict(os.environ, MUJOCO_GL="disable")
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    err = proc.stderr.read().decode() if proc.stderr else ""
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"simulate failed ({status}): {err}")
    m = json.loads(mjson.read_text())
    return {"rss_mb": usage.ru_maxrss / 1024, "wall_s": wall, "loop_s": m["wall_time_s"],
            "cpu_s": usage.ru_utime + usage.ru_stime, "sim_s": m["sim_time_s"],
            "rrd_mb": rrd.stat().st_size / 2**20 if record and rrd.exists() else 0.0,
            "status": m["status"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", type=int, default=100)
    ap.add_argument("--duration", type=float, default=600.0, help="simulated s")
    ap.add_argument("--dt", type=float, default=0.002, help="physics timestep, s")
    ap.add_argument("--rate", type=float, default=25.0, help="recording rate, Hz")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each case")
    args = ap.parse_args()
    leg = 2.0 * args.duration + 100.0  # a straight path that outlasts the run at 2 m/s
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sc = tmp / "bench_memory.toml"
        sc.write_text(SCENARIO.format(duration=args.duration, dt=args.dt, rate=args.rate,
                                      drones=args.drones, leg=leg))
        print(f"{args.drones} drones, {args.duration:g} s simulated, physics {args.dt} s, "
              f"control 0.01 s, recording at {args.rate:g} Hz")
        print(f"{'case':<10} {'peak RSS MB':>12} {'process s':>10} {'loop s':>8} {'CPU s':>8} "
              f"{'x real time':>12} {'.rrd MB':>8}  status")
        rows: dict[str, list[dict]] = {"record": [], "no-record": []}
        for _ in range(args.repeat):
            for case in ("no-record", "record"):
                r = run_case(sc, tmp, record=case == "record")
                rows[case].append(r)
                print(f"{case:<10} {r['rss_mb']:>12.0f} {r['wall_s']:>10.1f} {r['loop_s']:>8.1f} "
                      f"{r['cpu_s']:>8.1f} {r['sim_s'] / r['loop_s']:>12.2f} "
                      f"{r['rrd_mb']:>8.1f}  {r['status']}", flush=True)
        best = {k: min(v, key=lambda r: r["loop_s"]) for k, v in rows.items()}
        rec, off = best["record"], best["no-record"]
        print(f"recording on / off: loop {rec['loop_s'] / off['loop_s']:.3f}x, process "
              f"{rec['wall_s'] / off['wall_s']:.3f}x, CPU {rec['cpu_s'] / off['cpu_s']:.3f}x; "
              f"peak RSS with recording {rec['rss_mb']:.0f} MB (target <= 2048 MB, <= 1.3x)")


if __name__ == "__main__":
    main()
