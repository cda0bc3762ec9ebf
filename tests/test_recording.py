"""Tests of the rerun recorder on a small synthetic run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mjquad.io.recording import recording_id, write_rrd
from mjquad.io.result import Result, Route, Trajectory
from mjquad.state import Event, Obstacle

N_DRONES = 3
N_SAMPLES = 50


def _result() -> Result:
    rng = np.random.default_rng(0)
    T, N = N_SAMPLES, N_DRONES
    t = np.arange(T) * 0.02
    p = np.zeros((T, N, 3))
    p[:, :, 0] = np.arange(N)[None, :] + 0.1 * t[:, None]
    p[:, :, 2] = np.minimum(t, 0.5)[:, None]
    yaw = 0.2 * t[:, None] * np.ones((1, N))
    q = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=-1)  # w, x, y, z
    p_ref = p.copy()
    p_ref[: T // 2, :, 2] = 0.5  # piecewise constant reference for half the run
    active = np.ones((T, N), dtype=bool)
    active[40:, 2] = False  # drone 2 stops
    rpm = 5000.0 + 10.0 * rng.standard_normal((T, N, 4))
    traj = Trajectory(
        t_s=t,
        p_W=p,
        q_WB=q,
        v_W=np.zeros((T, N, 3)),
        w_B=np.zeros((T, N, 3)),
        p_ref_W=p_ref,
        yaw_ref_rad=yaw,
        u=np.zeros((T, N, 4)),
        rotor_cmd_rpm=rpm,
        rotor_speed_rpm=rpm,
        thrust_n=np.ones((T, N, 4)),
        active=active,
        z_meas_m=p[:, :, 2] + 0.01 * rng.standard_normal((T, N)),
        slot_W=p + 0.1,
        leader=np.zeros(T, dtype=int),
        wind_W=np.ones((T, N, 3)),
        drag_W=0.1 * np.ones((T, N, 3)),
    )
    return Result(
        scenario="unit",
        controller="pid",
        seed=7,
        status="collision",
        message="drone 2 hit obstacle 1",
        trajectory=traj,
        events=(
            Event(t_s=0.2, kind="reconfiguration", drone=None, message="new formation"),
            Event(t_s=0.8, kind="collision", drone=2, message="hit obstacle 1"),
        ),
        obstacles=(
            Obstacle(shape="box", center_m=(2.0, 1.0, 0.5), size_m=(1.0, 0.5, 1.0)),
            Obstacle(shape="cylinder", center_m=(-1.0, 2.0, 1.0), size_m=(0.3, 2.0)),
        ),
        roles=("leader", "follower", "follower"),
        physics_steps=T * 10,
        physics_timestep_s=0.002,
        control_timestep_s=0.02,
        wall_time_s=0.1,
        route=Route(start_m=(0.0, 0.0), altitude_m=0.5),
        initial_p_W=p[0],
        metrics={"rmse_m": 0.1},
    )


@pytest.fixture(scope="module")
def rrd(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "nested" / "run.rrd"
    returned = write_rrd(_result(), out)
    assert returned == out
    return out


def test_file_written(rrd: Path) -> None:
    assert rrd.is_file()
    assert rrd.stat().st_size > 0


def test_rrd_verify(rrd: Path) -> None:
    cli = Path(sys.executable).parent / "rerun"
    if not cli.exists():
        pytest.skip(f"rerun CLI not found at {cli}")
    proc = subprocess.run(
        [str(cli), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_pose_samples_read_back(rrd: Path) -> None:
    from rerun.chunk import RrdReader

    reader = RrdReader(rrd)
    chunks = (
        reader.stream()
        .filter(content="/world/drones/0", has_timeline="sim_time")
        .filter(components="Transform3D:translation")
        .to_chunks()
    )
    assert sum(c.num_rows for c in chunks) == N_SAMPLES
    assert len(reader.blueprints()) == 1


def test_recording_id_is_deterministic() -> None:
    assert recording_id(_result()) == recording_id(_result())


def test_unknown_obstacle_shape(tmp_path: Path) -> None:
    import dataclasses

    bad = dataclasses.replace(
        _result(), obstacles=(Obstacle(shape="cone", center_m=(0, 0, 0), size_m=(1.0,)),)
    )
    with pytest.raises(ValueError, match="cone"):
        write_rrd(bad, tmp_path / "bad.rrd")


def test_large_team_plots_first_ten_only(tmp_path: Path) -> None:
    import dataclasses

    from rerun.chunk import RrdReader

    small = _result().trajectory
    arrays = {
        f.name: np.repeat(getattr(small, f.name)[:5, :1], 12, axis=1)
        for f in dataclasses.fields(small)
        if f.name not in ("t_s", "leader")
    }
    team = dataclasses.replace(small, t_s=small.t_s[:5], leader=small.leader[:5], **arrays)
    out = write_rrd(dataclasses.replace(_result(), trajectory=team), tmp_path / "team.rrd")
    paths = {c.entity_path for c in RrdReader(out).stream().to_chunks()}
    assert "/world/drones/11" in paths
    assert "/plots/position/9/x" in paths
    assert "/plots/position/10/x" not in paths
