"""Streamed runs: metrics accumulated block by block equal the full-resolution metrics, the
decimated trajectory stays within its budget, the recording is written while the run goes
(at the recording rate, events exact), and memory does not grow with simulated time."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from mjquad import sim
from mjquad.io import metrics, result, scenario
from mjquad.io.accumulate import MetricsAccumulator, separation_per_sample
from mjquad.io.result import Result, Route, Trajectory
from mjquad.io.stepresponse import step_metrics
from mjquad.io.stream import Decimated, StreamConfig, sample_bytes
from mjquad.state import Event, Obstacle

#: Relative tolerance between block-wise and one-block sums: they add the same float64
#: terms in a different order; over <= 10^5 terms that differs by ~10^5 x 1.1e-16 at most.
RTOL = 1e-10
GOLDEN = Path(__file__).parent / "golden"
RERUN = Path(sys.executable).parent / "rerun"


def _synthetic(moving: bool, seed: int = 0) -> Result:
    """25 s of 4 drones at 100 Hz: a take-off step, a path (or hover), gusts (the last one
    incomplete), a leader handover, a failure, a drone stopped and restarted, an obstacle."""
    rng = np.random.default_rng(seed)
    T, N, dt = 2500, 4, 0.01
    t = dt * np.arange(1, T + 1)
    z0 = 0.08
    z = 5.0 - (5.0 - z0) * np.exp(-t / 0.8)[:, None] * np.cos(2.0 * t)[:, None]
    p = np.zeros((T, N, 3))
    p[:, :, 0] = np.cumsum(0.02 * rng.standard_normal((T, N)), axis=0) + 3.0 * np.arange(N)
    p[:, :, 1] = np.cumsum(0.02 * rng.standard_normal((T, N)), axis=0)
    p[:, :, 2] = z + 0.01 * rng.standard_normal((T, N))
    if moving:
        p[:, :, 0] += np.clip(t - 5.0, 0.0, None)[:, None] * 2.0
    p_ref = p + 0.05 * rng.standard_normal((T, N, 3))
    p_ref[:, :, 2] = 5.0
    active = np.ones((T, N), dtype=bool)
    active[1500:, 0] = False  # drone 0 fails at 15 s
    active[1200:1300, 3] = False  # drone 3 stops at 12 s and restarts at 13 s (in a gust)
    leader = np.where(t < 15.0, 0, 1)
    q = np.zeros((T, N, 4))
    q[..., 0] = 1.0
    traj = Trajectory(
        t_s=t, p_W=p, q_WB=q, v_W=np.zeros((T, N, 3)), w_B=np.zeros((T, N, 3)), p_ref_W=p_ref,
        yaw_ref_rad=np.zeros((T, N)), u=np.zeros((T, N, 4)),
        rotor_cmd_rpm=np.full((T, N, 4), 2700.0), rotor_speed_rpm=np.full((T, N, 4), 2700.0),
        thrust_n=np.ones((T, N, 4)), active=active, z_meas_m=p[:, :, 2],
        slot_W=p + 0.3 * rng.standard_normal((T, N, 3)), leader=leader,
        wind_W=np.zeros((T, N, 3)), drag_W=np.zeros((T, N, 3)))
    route = Route(start_m=(0.0, 0.0), altitude_m=5.0,
                  waypoints_m=((30.0, 0.0), (30.0, 20.0)) if moving else (), speed_mps=2.0,
                  depart_s=5.0 if moving else 0.0)
    gusts = ((8.0, 10.0, 1.0), (12.5, 14.5, -1.0), (20.0, 22.0, 1.0), (24.5, 26.5, -1.0))
    return Result(
        scenario="synthetic", controller="pid", seed=seed, status="completed", message="",
        trajectory=traj, events=(Event(15.0, "failure", 0, "drone 0 motors cut"),),
        obstacles=(Obstacle("box", (20.0, 8.0, 5.0), (4.0, 4.0, 10.0)),),
        roles=("leader", "follower", "follower", "follower"), physics_steps=2 * T,
        physics_timestep_s=0.005, control_timestep_s=dt, wall_time_s=1.0, route=route,
        initial_p_W=np.column_stack([p[0, :, :2], np.full(N, z0)]), hull_radius_m=0.3,
        zone_radius_m=20.0, gust_windows=gusts)


def _slice(tr: Trajectory, a: int, b: int) -> Trajectory:
    return Trajectory(**{f.name: getattr(tr, f.name)[a:b] for f in dataclasses.fields(tr)})


def _streamed(r: Result, rng: np.random.Generator, max_block: int) -> dict:
    acc = MetricsAccumulator.for_result(r)
    T, a = len(r.trajectory.t_s), 0
    while a < T:
        b = a + int(rng.integers(1, max_block + 1))
        acc.update(_slice(r.trajectory, a, b))
        a = b
    return acc.finish(r)


def _diffs(got, want, path: str = "", rtol: float = RTOL) -> list[str]:
    """Where two metrics documents differ: floats beyond rtol, anything else at all."""
    if isinstance(want, dict):
        if set(got) != set(want):
            return [f"{path}: keys {sorted(got)} != {sorted(want)}"]
        return [d for k in want if k not in ("wall_time_s", "real_time_factor")
                for d in _diffs(got[k], want[k], f"{path}.{k}", rtol)]
    if isinstance(want, list):
        if len(got) != len(want):
            return [f"{path}: length {len(got)} != {len(want)}"]
        return [d for k, (g, w) in enumerate(zip(got, want, strict=True))
                for d in _diffs(g, w, f"{path}[{k}]", rtol)]
    if isinstance(want, float) and isinstance(got, float):
        same = math.isclose(got, want, rel_tol=rtol, abs_tol=1e-12) or (
            math.isnan(got) and math.isnan(want))
        return [] if same else [f"{path}: {got!r} != {want!r}"]
    return [] if got == want else [f"{path}: {got!r} != {want!r}"]


@pytest.mark.parametrize("moving", [True, False], ids=["mission", "hover"])
@pytest.mark.parametrize("max_block", [1, 7, 256])
def test_block_wise_metrics_equal_the_one_block_metrics(moving, max_block):
    r = _synthetic(moving)
    want = metrics.clean(metrics.compute(r))
    got = metrics.clean(_streamed(r, np.random.default_rng(max_block), max_block))
    assert not _diffs(got, want), _diffs(got, want)[:10]
    gusts = want["drones"][1]["gusts"]["per_gust"]
    assert [g["start_s"] for g in gusts] == [8.0, 12.5, 20.0]  # the 4th is incomplete
    assert want["drones"][3]["gusts"]["per_gust"][1]["rms_deviation_m"] is None  # stopped


def test_one_block_metrics_agree_with_direct_formulas():
    """Independent oracles: the step-response function, brute-force separation, RMS."""
    r = _synthetic(moving=True)
    m = metrics.compute(r)
    tr = r.trajectory
    win = tr.t_s < 5.0  # the mission departs at 5 s
    for i in range(4):
        sm = step_metrics(np.r_[0.0, tr.t_s[win]], np.r_[r.initial_p_W[i, 2],
                                                         tr.p_W[win, i, 2]], 5.0)
        alt = m["drones"][i]["altitude"]
        assert alt["rise_time_s"] == sm.rise_time_s
        assert alt["settling_time_s"] == sm.settling_time_s
        assert alt["overshoot_pct"] == pytest.approx(sm.overshoot_pct, rel=1e-14)
        assert alt["steady_state_error_m"] == sm.steady_state_error_m
        sel = (tr.t_s >= 5.0) & tr.active[:, i]
        err = np.linalg.norm(tr.p_W[sel, i] - tr.p_ref_W[sel, i], axis=1)
        assert m["drones"][i]["tracking_error_rms_m"] == pytest.approx(
            np.sqrt(np.mean(err**2)), rel=1e-12)
    best = np.inf
    for k in range(len(tr.t_s)):
        q = tr.p_W[k][tr.active[k]]
        d = np.linalg.norm(q[:, None] - q[None], axis=-1)[np.triu_indices(len(q), 1)]
        best = min(best, d.min())
    assert m["team"]["min_separation_m"] == best
    lead = tr.p_W[np.arange(len(tr.t_s)), tr.leader, :2]
    flying = tr.t_s >= 5.0
    flown = np.linalg.norm(np.diff(lead, axis=0), axis=1)[flying[1:]].sum()
    assert m["team"]["path_length_overhead"] == pytest.approx(flown / 50.0 - 1.0, rel=1e-12)


def test_separation_matches_numpy_bit_for_bit():
    rng = np.random.default_rng(3)
    p = 100.0 * rng.standard_normal((50, 30, 3))
    active = rng.random((50, 30)) > 0.2
    got = separation_per_sample(p, active)
    for k in range(50):
        q = p[k][active[k]]
        want = np.linalg.norm(q[:, None] - q[None], axis=-1)[np.triu_indices(len(q), 1)].min()
        assert got[k] == want


@pytest.mark.parametrize("n", [2, 5, 24, 25, 40, 100, 300])
def test_separation_kernel_equals_pdist_on_random_teams(n):
    # The cell-grid kernel against the O(N^2) pdist reference, exactly: random clouds, lattices
    # (ties, coincident drones), lines and planes (flat grids), far outliers, inactive drones,
    # NaN and infinite coordinates.
    from mjquad.io.accumulate import separation_per_sample_reference

    rng = np.random.default_rng(n)
    T = 40
    clouds = [100.0 * rng.standard_normal((T, n, 3)), np.round(5.0 * rng.random((T, n, 3))),
              np.repeat(rng.random((T, 1, 3)), n, axis=1)]
    line = np.zeros((T, n, 3))
    line[:, :, 0] = 1000.0 * rng.random((T, n))
    plane = rng.random((T, n, 3))
    plane[:, :, 2] = 2.0
    outlier = 1e-3 * rng.random((T, n, 3))
    outlier[:, 0] = 1e4
    clouds += [line, plane, outlier]
    for kind, p in enumerate(clouds):
        for frac in (0.0, 0.3, 0.95):
            active = rng.random((T, n)) >= frac
            q = p.copy()
            if kind == 0:
                q[rng.random((T, n)) < 0.03, 1] = np.nan
                q[rng.random((T, n)) < 0.03, 2] = np.inf
            got = separation_per_sample(q, active)
            want = separation_per_sample_reference(q, active)
            np.testing.assert_array_equal(got, want)  # NaN where pdist's minimum is NaN
    assert np.isinf(separation_per_sample(np.zeros((3, 1, 3)), np.ones((3, 1), bool))).all()


def test_decimated_keeps_every_stride_th_step_within_capacity():
    n, cap = 2, 10
    tr = _slice(_synthetic(moving=True).trajectory, 0, 100)
    tr = Trajectory(**{f.name: (v[:, :n] if (v := getattr(tr, f.name)).ndim > 1 else v)
                       for f in dataclasses.fields(tr)})
    d = Decimated(n, cap)
    for a in range(0, 100, 7):
        d.add(_slice(tr, a, a + 7), a)
        assert d.size <= cap
    out = d.trajectory()
    # 100 steps into 10 slots: the stride doubles to 16 (ceil(100 / 16) = 7 kept).
    assert d.stride == 16 and len(out.t_s) == 7
    np.testing.assert_array_equal(out.t_s, tr.t_s[::16])
    np.testing.assert_array_equal(out.p_W, tr.p_W[::16])


def _two_drones(steps: int) -> Trajectory:
    tr = _slice(_synthetic(moving=True).trajectory, 0, steps)
    return Trajectory(**{f.name: (v[:, :2] if (v := getattr(tr, f.name)).ndim > 1 else v)
                         for f in dataclasses.fields(tr)})


def test_a_handed_out_trajectory_does_not_change_when_the_log_goes_on():
    tr = _two_drones(60)
    d = Decimated(2, 16)
    d.add(_slice(tr, 0, 10), 0)
    first = d.trajectory()
    kept = {f.name: getattr(first, f.name).copy() for f in dataclasses.fields(Trajectory)}
    d.add(_slice(tr, 10, 14), 10)  # after the hand-out, into rows it does not show
    d.add(_slice(tr, 14, 60), 14)  # halves the buffer: moves the rows it shows
    assert d.stride > 1
    for name, value in kept.items():
        np.testing.assert_array_equal(getattr(first, name), value)
    np.testing.assert_array_equal(d.trajectory().t_s, tr.t_s[::d.stride])


def _times(rrd: Path, entity: str, component: str) -> np.ndarray:
    from rerun.chunk import RrdReader

    chunks = (RrdReader(rrd).stream().filter(content=entity, has_timeline="sim_time")
              .filter(components=component).to_chunks())
    out = []
    for c in chunks:
        rb = c.to_record_batch()
        out.append(rb.column(rb.schema.get_field_index("sim_time")).cast(pa.int64()).to_numpy())
    return np.sort(np.concatenate(out)) / 1e9 if out else np.zeros(0)


def _verify(rrd: Path) -> None:
    v = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True,
                       timeout=120)
    assert v.returncode == 0, v.stdout + v.stderr


def _short_failure(tmp_path: Path) -> scenario.Scenario:
    sc = scenario.from_dict({
        "name": "shortfail", "duration_s": 3.0, "team": {"size": 3, "formation": "wedge"},
        "mission": {"altitude_m": 2.0, "waypoints_m": [[20.0, 0.0]], "depart_s": 1.0},
        "failures": [{"drone": 2, "at_s": 1.244}]}, source=str(tmp_path / "s.toml"))
    return sc


def test_a_streamed_run_records_at_the_rate_with_exact_events(tmp_path):
    sc = _short_failure(tmp_path)
    rrd = tmp_path / "run.rrd"
    full = sim.run(sc)
    st = sim.run(sc, stream=StreamConfig(rrd_path=rrd, rate_hz=25.0))
    assert not _diffs(metrics.clean(st.metrics), metrics.clean(full.metrics))
    assert st.sample_stride == 1 and len(st.trajectory.t_s) == 300
    _verify(rrd)
    # 300 control steps at 100 Hz, every 4th recorded (25 Hz): steps 0, 4, ..., 296.
    poses = _times(rrd, "/world/drones/0", "Transform3D:translation")
    np.testing.assert_allclose(poses, full.trajectory.t_s[::4], atol=1e-6)
    # The failure is applied at the first control step that starts at or after 1.244 s, at
    # 1.25 s; the first sample with the motors off is at 1.26 s, step 125, not a recorded
    # one (125 % 4 != 0). The event and the colour change keep their exact times.
    fail_t = next(e.t_s for e in full.events if e.kind == "failure")
    assert fail_t == pytest.approx(1.25, abs=1e-9)
    colours = _times(rrd, "/world/drones/2/arms", "Boxes3D:colors")
    assert any(abs(c - 1.26) < 1e-6 for c in colours)  # ns on the timeline
    assert any(abs(c - fail_t) < 1e-6 for c in _times(rrd, "/events", "TextLog:text"))


def test_decimated_streamed_result_saves_loads_and_keeps_its_metrics(tmp_path):
    sc = dataclasses.replace(scenario.load("hover"), duration_s=4.0)
    st = sim.run(sc, stream=StreamConfig(trajectory_budget_bytes=100 * sample_bytes(1)))
    full = sim.run(sc)
    # 400 steps into 100 slots: stride 4, 100 samples kept.
    assert st.sample_stride == 4 and len(st.trajectory.t_s) == 100
    assert not _diffs(metrics.clean(st.metrics), metrics.clean(full.metrics))
    back = result.load(result.save(st, tmp_path / "st"))
    assert back.sample_stride == 4
    assert metrics.compute(back) == back.metrics
    with pytest.raises(ValueError, match="decimated"):
        metrics.compute(dataclasses.replace(back, metrics={}))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["wind", "failure", "obstacle", "reconfigure"])
def test_streamed_builtin_runs_match_the_golden_metrics(name, tmp_path):
    """The streamed path (blocks of 256 steps, recording on) against the stored
    full-resolution metrics, to the golden test's 1e-9."""
    rrd = tmp_path / f"{name}.rrd"
    r = sim.run(scenario.load(name), controller="pid", seed=0,
                stream=StreamConfig(rrd_path=rrd))
    got = json.loads(json.dumps(metrics.clean(r.metrics)))
    want = json.loads((GOLDEN / f"{name}_pid.json").read_text())
    assert not _diffs(got, want, rtol=1e-9), _diffs(got, want, rtol=1e-9)[:10]
    _verify(rrd)


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * 4096 / 2**20


@pytest.mark.slow
def test_soak_memory_does_not_grow_with_simulated_time(tmp_path):
    """100 drones for 100 s, recording on, with a 4 MB trajectory budget. Once the buffers
    are full (the recorder's 8 MB window of about 25 s, the decimated trajectory), resident
    memory grows by less than 0.25 MB per simulated second, 7 % of what keeping every sample
    costs (100 drones x 100 samples/s x 368 B = 3.5 MiB/s); about 0.08 MB/s is measured. What
    remains is native: rerun's index of the chunks written, kept for the file's footer."""
    sc = scenario.from_dict({
        "name": "soak", "duration_s": 100.0,
        "team": {"size": 100, "formation": "box", "spacing_m": 10.0},
        "mission": {"altitude_m": 10.0, "waypoints_m": [[400.0, 0.0]], "depart_s": 5.0}})
    built = sim.build(sc)
    samples: list[tuple[float, float]] = []

    def probe(t_s: float) -> None:
        if not samples or t_s - samples[-1][0] >= 1.0:
            samples.append((t_s, _rss_mb()))

    r = sim.execute(built, stream=StreamConfig(rrd_path=tmp_path / "soak.rrd",
                                               trajectory_budget_bytes=4 * 2**20),
                    progress=probe)
    assert r.status == "completed", r.message
    t, rss = np.array(samples).T
    late = t >= 30.0
    slope = np.polyfit(t[late], rss[late], 1)[0]
    full_rate = 100 * 100 * sample_bytes(1) / 2**20
    print(f"RSS {rss[0]:.0f} MB at the start, {rss[late][0]:.0f} -> {rss[-1]:.0f} MB from "
          f"30 s on: {slope * 1e3:.1f} kB per simulated s (every sample kept: "
          f"{full_rate * 1e3:.0f} kB/s)")
    assert slope < 0.25, slope
    assert r.sample_stride > 1  # the trajectory was thinned to fit its budget
