"""Long runs are visible: progress on stderr (plain lines off a terminal, a bar on one,
nothing with --quiet), and durations beyond one simulated day are refused."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys

import pytest

from mjquad.io import scenario
from mjquad.io.progress import Progress, format_duration

CLI = [sys.executable, "-m", "mjquad.cli"]
LINE = re.compile(r"^progress: t = (\d+\.\d\d) / (\d+\.\d\d) s simulated \((\d+) %\), "
                  r"(\d+\.\d)x real time, (.+) left$")


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_plain_lines_report_time_rate_and_time_left():
    out, clock = io.StringIO(), Clock()
    p = Progress(100.0, stream=out, tty=False, every_s=10.0, clock=clock)
    p(0.0)  # the first call starts the clocks
    for k in range(1, 81):  # 1 simulated s per 0.25 s of wall time: 4x real time
        clock.now += 0.25
        p(float(k))
    lines = out.getvalue().splitlines()
    # A line every 10 s of wall time: at 10 s and 20 s (t = 40 s and 80 s).
    assert len(lines) == 2 == p.lines
    got = [LINE.match(x).groups() for x in lines]
    # At t = 40 s: 40 % done, 4.0x real time, (100 - 40) / 4 = 15 s left; at 80 s: 5 s.
    assert got == [("40.00", "100.00", "40", "4.0", "15 s"), ("80.00", "100.00", "80", "4.0",
                                                              "5 s")]


def test_a_terminal_gets_a_bar_redrawn_in_place_and_cleared():
    out, clock = io.StringIO(), Clock()
    p = Progress(10.0, stream=out, tty=True, clock=clock)
    p(0.0)
    clock.now += 0.4  # before the half-second delay: nothing
    p(1.0)
    assert out.getvalue() == ""
    clock.now += 0.2
    p(2.0)
    text = out.getvalue()
    assert text.startswith("\r[####") and " 20 %" in text and "3.3x real time" in text
    assert "\n" not in text
    p.close()
    assert out.getvalue().endswith("\r\x1b[K")


def test_quiet_writes_nothing():
    out, clock = io.StringIO(), Clock()
    p = Progress(10.0, stream=out, quiet=True, tty=False, every_s=0.1, clock=clock)
    for k in range(10):
        clock.now += 1.0
        p(float(k))
    p.close()
    assert out.getvalue() == ""


def test_durations_read_well():
    assert [format_duration(s) for s in (0.4, 59.6, 61, 3599, 7260, float("inf"))] == [
        "0 s", "1 min 00 s", "1 min 01 s", "59 min 59 s", "2 h 01 min", "?"]


def _run(args, tmp_path):
    env = dict(os.environ, MUJOCO_GL="disable")
    return subprocess.run(CLI + args, cwd=tmp_path, capture_output=True, text=True, env=env,
                          timeout=600)


def test_simulate_prints_plain_progress_lines_when_stderr_is_not_a_terminal(tmp_path):
    sc = tmp_path / "p.toml"
    sc.write_text('name = "p"\nduration_s = 4.0\n[mission]\naltitude_m = 2.0\n')
    r = _run(["simulate", "--scenario", str(sc), "--no-record", "--progress-every", "0.02"],
             tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stderr.splitlines()
    assert lines and all(LINE.match(x) for x in lines), lines
    times = [float(LINE.match(x).group(1)) for x in lines]
    assert times == sorted(times) and 0 < times[0] and times[-1] <= 4.0
    assert all(LINE.match(x).group(2) == "4.00" for x in lines)
    assert all(float(LINE.match(x).group(4)) > 0 for x in lines)


def _on_a_terminal(args: list[str], tmp_path) -> tuple[int, str]:
    """Runs the CLI with stderr on a pseudo-terminal; (exit code, what stderr got)."""
    import pty

    master, slave = pty.openpty()
    env = dict(os.environ, MUJOCO_GL="disable")
    proc = subprocess.Popen(CLI + args, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                            stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # the child closed its end
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=600)
    os.close(master)
    return proc.returncode, b"".join(chunks).decode()


@pytest.mark.slow
def test_simulate_draws_a_bar_on_a_terminal_and_quiet_silences_it(tmp_path):
    sc = tmp_path / "p.toml"
    # Long enough that the run outlasts the bar's first-draw delay (BAR_DELAY_S of wall
    # time) even at 300x real time.
    sc.write_text('name = "p"\nduration_s = 200.0\n[mission]\naltitude_m = 2.0\n')
    code, text = _on_a_terminal(["simulate", "--scenario", str(sc), "--no-record"], tmp_path)
    assert code == 0
    assert "\r[" in text and "x real time" in text and "progress:" not in text
    assert text.endswith("\r\x1b[K")  # the bar is cleared at the end
    code, text = _on_a_terminal(["simulate", "--scenario", str(sc), "--no-record", "--quiet"],
                                tmp_path)
    assert code == 0 and text == ""


def test_a_duration_beyond_one_day_is_refused(tmp_path):
    with pytest.raises(scenario.ScenarioError,
                       match=r"x.toml: duration_s = 1000000000000.0: must be <= 86400 s"):
        scenario.from_dict({"duration_s": 1e12}, source="x.toml")
    assert scenario.from_dict({"duration_s": 86400.0}).duration_s == 86400.0
    sc = tmp_path / "long.toml"
    sc.write_text("duration_s = 1e12\n")
    r = _run(["simulate", "--scenario", str(sc)], tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "long.toml: duration_s = 1000000000000.0: must be <= 86400 s" in lines[0]
