"""`mjquad sweep` and the sweep engine: rows equal `mjquad simulate`'s metrics, the table is
the same for any worker count and on Ray, overrides are validated like the scenario file,
resuming flies only the missing runs, and a failed run is a row with its status."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mjquad import cli
from mjquad.io import result as result_mod
from mjquad.resources import scenario_dir
from mjquad.sweep import TIMING_COLUMNS, Job, flatten, materialise, run_job, summarise
from mjquad.sweep.columns import fill_counts
from mjquad.sweep.engine import work
from mjquad.sweep.stats import interval
from mjquad.sweep.table import read_rows

#: The sweep's overrides: a short hover with altimeter noise, so that every seed differs.
SETS = ["duration_s=2.0", "sensors.altitude_noise_std_m=0.05"]


def _sweep(out: Path, *extra: str, seeds: str = "0:2") -> int:
    args = ["sweep", "--scenario", "hover", "--seeds", seeds, "--controllers", "pid",
            "backstepping", "--out", str(out), "--quiet"]
    for s in SETS:
        args += ["--set", s]
    return cli.main(args + list(extra))


def _untimed(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """The reference sweep: 2 controllers x 2 seeds in this process (--workers 1)."""
    out = tmp_path_factory.mktemp("sweep") / "w1"
    assert _sweep(out, "--workers", "1") == 0
    return out


def test_rows_equal_simulate_metrics(base: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # whatever else `simulate` writes by default stays here
    # The same scenario as a file, flown by `mjquad simulate` with each seed.
    text = (scenario_dir() / "hover.toml").read_text().replace("duration_s = 20.0",
                                                               "duration_s = 2.0")
    text += "\n[sensors]\naltitude_noise_std_m = 0.05\n"
    path = tmp_path / "hover.toml"
    path.write_text(text)
    rows = read_rows(base)
    assert [(r["controller"], r["seed"]) for r in rows] == [
        ("pid", 0), ("pid", 1), ("backstepping", 0), ("backstepping", 1)]
    for r in rows[1:3]:  # pid seed 1, backstepping seed 0
        mjson = tmp_path / f"{r['controller']}{r['seed']}.json"
        assert cli.main(["simulate", "--scenario", str(path), "--controller", r["controller"],
                         "--seed", str(r["seed"]), "--no-record", "--metrics", str(mjson),
                         "--quiet"]) == 0
        want = flatten(json.loads(mjson.read_text()))
        got = {k: v for k, v in r.items() if k.startswith("metric.")}
        # Same seed, same code: bit-identical, not merely close.
        assert _untimed([got]) == _untimed([want])
        assert r["status"] == "completed" and r["duration_s"] == 2.0
    # The seeds differ (altimeter noise): a sweep that ignored the seed would not pass.
    err = [r["metric.drones.0.tracking_error_rms_m"] for r in rows]
    assert err[0] != err[1] and err[2] != err[3]


def test_two_workers_give_the_same_table(base: Path, tmp_path: Path) -> None:
    assert _sweep(tmp_path, "--workers", "2") == 0
    assert _untimed(read_rows(tmp_path)) == _untimed(read_rows(base))


@pytest.mark.slow
def test_ray_gives_the_same_table(base: Path, tmp_path: Path) -> None:
    if importlib.util.find_spec("ray") is None:  # not imported here: see ray_backend.connect
        pytest.skip("ray is not installed (pip install 'mjquad[ray]')")
    # A local Ray instance (127.0.0.1 only) that the command starts and stops.
    assert _sweep(tmp_path, "--ray", "--workers", "2") == 0
    assert _untimed(read_rows(tmp_path)) == _untimed(read_rows(base))


def test_payload_needs_no_files(tmp_path: Path) -> None:
    """What ships to a Ray node is self-contained: the files may be gone on the worker."""
    scen = tmp_path / "short.toml"
    scen.write_text('name = "short"\nduration_s = 1.0\n[controller]\ntype = "pid"\n'
                    f'gains = "{tmp_path / "mine.toml"}"\n')
    (tmp_path / "mine.toml").write_text((scenario_dir().parent / "gains" /
                                         "pid_default.toml").read_text())
    payload = materialise(Job(str(scen), "pid", 0))
    scen.unlink()
    (tmp_path / "mine.toml").unlink()
    row, files = work(payload)
    assert row["status"] == "completed", row["message"]
    assert row["scenario"] == "short" and row["metric.sim_time_s"] == 1.0 and files == {}


@pytest.mark.parametrize("flag, text, named", [
    ("--set", "wind.speedx=5", "wind.speedx = 5: unknown key"),
    ("--set", "team.leader=3", "team.leader = 3: must be < team.size = 1"),
    ("--grid", "wind.speed_mps=1.0,-2.0", "wind.speed_mps = -2.0"),
    ("--set", "duration_s", "--set 'duration_s': expected section.key=value"),
    ("--set", "duration_s.x=1", "duration_s is a value, not a table"),
])
def test_overrides_are_validated(tmp_path: Path, capsys, flag: str, text: str,
                                 named: str) -> None:
    out = tmp_path / "never"
    args = ["sweep", "--scenario", "hover", "--seeds", "0:2", "--out", str(out), flag, text]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and named in err and "Traceback" not in err, err
    assert not out.exists()  # nothing flew, nothing was written


def test_bad_seeds_exit_2(capsys) -> None:
    assert cli.main(["sweep", "--scenario", "hover", "--seeds", "5:2", "--out", "/tmp/x"]) == 2
    assert "--seeds = 5:2" in capsys.readouterr().err


def test_resume_flies_only_missing_runs(base: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "resume"
    out.mkdir()
    for ext in ("parquet", "csv"):
        (out / f"runs.{ext}").write_bytes((base / f"runs.{ext}").read_bytes())
    assert _sweep(out, seeds="0:3") == 0
    printed = capsys.readouterr().out
    assert "4 already in" in printed and "2 to fly" in printed, printed
    rows = read_rows(out)
    assert [(r["controller"], r["seed"]) for r in rows] == [
        ("pid", 0), ("pid", 1), ("pid", 2), ("backstepping", 0), ("backstepping", 1),
        ("backstepping", 2)]
    old = {r["job_id"]: r for r in read_rows(base)}
    # The old rows were kept, not flown again: even their wall times are the same.
    assert all(r == old[r["job_id"]] for r in rows if r["job_id"] in old)
    assert sum(r["job_id"] in old for r in rows) == 4


def test_failed_runs_are_rows(tmp_path: Path) -> None:
    box = '[{shape = "box", center_m = [0.0, 0.0, 3.0], size_m = [4.0, 4.0, 1.0]}]'
    code = cli.main(["sweep", "--scenario", "hover", "--seeds", "0", "--set", "duration_s=3",
                     "--set", f"obstacles={box}", "--out", str(tmp_path), "--quiet",
                     "--record"])
    assert code == 3  # the sweep finished, a run ended early
    (row,) = read_rows(tmp_path)
    # The drone climbs straight into the box above its start (bottom at 2.5 m).
    assert row["status"] == "collision" and "hit obstacle0" in row["message"]
    assert row["metric.events.collision"] == 1 and row["metric.team.mission_complete"] is False
    # --record kept the run: its Result measures to the row, and its recording.
    run_dir = tmp_path / "runs" / row["job_id"]
    saved = result_mod.load(run_dir / "result.npz")
    assert saved.status == "collision" and saved.trajectory.t_s[-1] < 3.0
    assert _untimed([flatten(saved.metrics)]) == _untimed(
        [{k: v for k, v in row.items() if k.startswith("metric.")}])
    assert (run_dir / "run.rrd").stat().st_size > 0
    # A run that raises is an `error` row, not an exception out of the engine.
    covers = '[{shape = "box", center_m = [0.0, 0.0, 1.0], size_m = [4.0, 4.0, 2.0]}]'
    from mjquad.sweep.job import parse_value

    row = run_job(Job("hover", "pid", 0, (("obstacles", parse_value(covers)),)))
    assert row["status"] == "error" and "covers the start" in row["message"]


def test_flatten_rule() -> None:
    doc = {"scenario": "s", "seed": 0, "sim_time_s": 2.0, "counters": {"c": 1},
           "team": {"min_separation_m": float("nan")},
           "drones": [{"id": 0, "role": "leader", "failed": False, "e_m": 1.0,
                       "altitude": {"rise_s": None}},
                      {"id": 1, "role": "follower", "failed": True, "e_m": 3.0,
                       "altitude": {"rise_s": 2.0}}],
           "detours": [{"t_s": 1.0}], "events": [{"kind": "failure"}, {"kind": "failure"}]}
    f = flatten(doc)
    assert f["metric.team.min_separation_m"] is None  # non-finite: does not apply
    assert f["metric.drones.1.e_m"] == 3.0 and "metric.drones.0.role" not in f
    assert f["metric.drones.mean.e_m"] == 2.0 and f["metric.drones.max.e_m"] == 3.0
    assert f["metric.drones.mean.failed"] == 0.5  # the fraction of the team that failed
    assert f["metric.drones.mean.altitude.rise_s"] == 2.0  # over the drones it applies to
    assert f["metric.events.failure"] == 2 and f["metric.detours.count"] == 1
    assert "metric.scenario" not in f and "metric.seed" not in f
    rows = [{"status": "completed", **f}, {"status": "completed"}]
    fill_counts(rows)
    assert rows[1]["metric.events.failure"] == 0


def test_summary_interval() -> None:
    # n = 4, mean 2.5, s = sqrt(5/3); t(0.975, 3) = 3.182 (Student's t table).
    ci = interval([1.0, 2.0, 3.0, 4.0])
    half = 3.182 * math.sqrt(5 / 3) / 2
    assert ci["n"] == 4 and ci["mean"] == 2.5 and ci["std"] == pytest.approx(math.sqrt(5 / 3))
    assert ci["ci95_high"] - 2.5 == pytest.approx(half, abs=1e-3 * half)
    assert interval([7.0])["std"] is None
    rows = [{"scenario": "s", "controller": c, "seed": s, "status": "completed",
             "metric.x": float(s + (10 if c == "b" else 0))} for c in "ab" for s in range(3)]
    summary = summarise(rows)
    assert [(r["controller"], r["mean"], r["n"]) for r in summary] == [("a", 1.0, 3),
                                                                     ("b", 11.0, 3)]


@pytest.mark.slow
def test_sigint_keeps_finished_rows_and_resumes(tmp_path: Path) -> None:
    args = [sys.executable, "-m", "mjquad", "sweep", "--scenario", "hover", "--seeds", "0:6",
            "--set", "duration_s=3.0", "--out", str(tmp_path), "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "MUJOCO_GL": "disable"})
    table = tmp_path / "runs.parquet"
    while not table.exists() and proc.poll() is None:
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the sweep finished before the signal arrived")
    assert proc.returncode == 130 and "interrupted by SIGINT" in err, err
    kept = read_rows(tmp_path)
    assert 1 <= len(kept) < 6 and all(r["status"] == "completed" for r in kept)
    res = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert f"{len(kept)} already in" in res.stdout
    assert [r["seed"] for r in read_rows(tmp_path)] == list(range(6))


@pytest.mark.parametrize("scenario, overrides, seeds", [
    ("noise", (("duration_s", 15.0),), (0, 1, 0)),
    ("turbulence", (("duration_s", 15.0),), (3, 4)),
    ("failure", (("duration_s", 50.0), ("comms.loss", 0.2), ("comms.latency_s", 0.02)), (1, 2)),
])
def test_a_world_flown_again_for_another_seed_gives_a_fresh_worlds_numbers(
        scenario, overrides, seeds) -> None:
    """A worker flies the world it flew last again when only the seed differs
    (sim.reseed): every metric and sample equals a world built for that seed."""
    from mjquad.sweep import engine

    payloads = [materialise(Job(scenario, "pid", s, overrides)) for s in seeds]
    fresh = []
    for p in payloads:
        engine.forget_world()
        fresh.append(engine.fly(p))
    engine.forget_world()
    again = [engine.fly(p) for p in payloads]  # the first builds, the others reuse
    engine.forget_world()
    for a, b in zip(fresh, again, strict=True):
        assert a.seed == b.seed and a.status == b.status
        assert _untimed([flatten(a.metrics)]) == _untimed([flatten(b.metrics)])
        for name in ("p_W", "u", "rotor_speed_rpm", "p_est_W", "wind_W", "active"):
            np.testing.assert_array_equal(getattr(a.trajectory, name),
                                          getattr(b.trajectory, name))
    assert fresh[0].metrics != fresh[1].metrics  # the seed matters in these scenarios
