"""SIGINT / SIGTERM stop a run at the next control step: status ``interrupted``, outputs
written and valid, one line on stderr, exit code 128 + the signal number."""

from __future__ import annotations

import json
import os
import re
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mjquad import sim
from mjquad.io import scenario
from mjquad.io.interrupt import StopSignals
from mjquad.io.stream import StreamConfig

CLI = [sys.executable, "-m", "mjquad.cli"]
RERUN = Path(sys.executable).parent / "rerun"
PROGRESS = re.compile(r"^progress: t = ")


def test_the_context_records_signals_and_restores_the_handlers():
    before = signal.getsignal(signal.SIGINT)
    with StopSignals() as stop:
        assert not stop.requested() and stop.reason() == "" and stop.exit_code == 0
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)  # let the interpreter run the handlers
        assert stop.requested() and stop.count == 2
        assert stop.name == "SIGTERM" and stop.exit_code == 143  # the first signal counts
    assert signal.getsignal(signal.SIGINT) is before
    with StopSignals() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)
        assert stop.exit_code == 130 and stop.reason() == "SIGINT"


@pytest.mark.parametrize("streamed", [False, True])
def test_a_stopped_run_ends_at_the_control_step_it_was_asked_to(streamed):
    sc = scenario.from_dict({"name": "stop", "duration_s": 5.0,
                             "mission": {"altitude_m": 2.0}})
    calls = []

    def stop() -> str:
        calls.append(1)
        return "SIGINT" if len(calls) >= 37 else ""

    r = sim.execute(sim.build(sc), stream=StreamConfig() if streamed else None, stop=stop)
    # stop() is asked after each control step; the 37th answer stops the run there.
    assert r.status == "interrupted" and r.message == "t=0.37 s: interrupted by SIGINT"
    assert len(r.trajectory.t_s) == 37 and r.physics_steps == 74
    assert r.metrics["status"] == "interrupted"
    assert r.metrics["sim_time_s"] == pytest.approx(0.37, abs=1e-12)
    assert r.metrics["team"]["mission_complete"] is False


def _env() -> dict:
    return dict(os.environ, MUJOCO_GL="disable", PYTHONUNBUFFERED="1")


def _lines_until(proc: subprocess.Popen, stream, pattern: re.Pattern, timeout_s: float):
    """Lines read from ``stream`` until one matches (returned with those before it)."""
    sel = selectors.DefaultSelector()
    sel.register(stream, selectors.EVENT_READ)
    lines, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if sel.select(timeout=0.5):
            line = stream.readline()
            if not line:
                break
            lines.append(line.rstrip("\n"))
            if pattern.search(lines[-1]):
                return lines
        elif proc.poll() is not None:
            break
    raise AssertionError(f"no line matching {pattern.pattern!r} in {timeout_s} s: {lines}")


def _verify(rrd: Path) -> None:
    v = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True,
                       timeout=120)
    assert v.returncode == 0, v.stdout + v.stderr


def _pose_rows(rrd: Path) -> int:
    from rerun.chunk import RrdReader

    chunks = (RrdReader(rrd).stream().filter(content="/world/drones/0", has_timeline="sim_time")
              .filter(components="Transform3D:translation").to_chunks())
    return sum(c.num_rows for c in chunks)


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_simulate_stops_on_a_signal_and_writes_valid_outputs(tmp_path, sig, code):
    rrd, mjson = tmp_path / "o.rrd", tmp_path / "o.json"
    proc = subprocess.Popen(
        CLI + ["simulate", "--scenario", "obstacle", "--out", str(rrd), "--metrics", str(mjson),
               "--progress-every", "0.2"],
        cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        seen = _lines_until(proc, proc.stderr, PROGRESS, 120)  # it is stepping
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == code, err
    lines = seen + err.splitlines()
    other = [x for x in lines if not PROGRESS.match(x)]
    name = signal.Signals(sig).name
    assert len(other) == 1 and other[0].startswith(f"mjquad: interrupted by {name} at t = "), \
        lines
    assert "Traceback" not in err
    m = json.loads(mjson.read_text())
    assert m["status"] == "interrupted" and m["message"].endswith(f"interrupted by {name}")
    assert 0 < m["sim_time_s"] < 200.0  # the obstacle scenario is 200 s long
    _verify(rrd)
    # Every 4th control step of the run so far is in the recording (25 Hz of 100 Hz).
    steps = round(m["sim_time_s"] / 0.01)
    assert _pose_rows(rrd) == (steps + 3) // 4
    assert f"wrote {mjson}" in out


@pytest.mark.slow
def test_quiet_simulate_interrupted_writes_exactly_one_stderr_line(tmp_path):
    rrd, mjson = tmp_path / "q.rrd", tmp_path / "q.json"
    proc = subprocess.Popen(
        CLI + ["simulate", "--scenario", "obstacle", "--out", str(rrd), "--metrics", str(mjson),
               "--quiet"],
        cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (rrd.exists() and rrd.stat().st_size > 20_000):  # poses are streaming
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 143
    assert len(err.splitlines()) == 1 and err.startswith("mjquad: interrupted by SIGTERM"), err
    assert json.loads(mjson.read_text())["status"] == "interrupted"
    _verify(rrd)


@pytest.mark.slow
def test_tune_stops_on_sigint_and_writes_the_best_gains_so_far(tmp_path):
    from mjquad.io import gains

    out = tmp_path / "g.toml"
    proc = subprocess.Popen(
        CLI + ["tune", "--controller", "pid", "--loop", "altitude", "--budget", "paper",
               "--out", str(out)],
        cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _lines_until(proc, proc.stdout, re.compile(r"^tuning "), 120)
        time.sleep(2.0)  # some simplex evaluations
        proc.send_signal(signal.SIGINT)
        stdout, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert len(err.splitlines()) == 1 and err.startswith("mjquad: interrupted by SIGINT"), err
    text = out.read_text()
    assert "interrupted." in text
    g = gains.load("pid", str(out))  # a valid gain file
    before, after = map(float, re.search(r"Cost ([\d.]+) -> ([\d.]+)", text).groups())
    # The best so far includes the start, so tuning never writes worse gains.
    assert after <= before
    assert np.isfinite(g.z_kp) and g.z_kp > 0
    assert f"wrote {out}" in stdout
