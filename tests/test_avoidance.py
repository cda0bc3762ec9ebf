"""Obstacle avoidance: ray sensing, the safety-zone trigger, half circles, blocked ways."""

import dataclasses

import numpy as np
import pytest

from mjquad import sim
from mjquad.io import scenario
from mjquad.state import Obstacle
from mjquad.team.avoidance import AvoidanceConfig, Guide
from mjquad.team.mission import Mission
from mjquad.team.sensing import NoObstacleSensor, RayFan


def test_rays_measure_the_distance_to_an_obstacle_face_and_ignore_drones():
    from dm_control import mjcf

    from mjquad.physics.arena import TeamArena

    arena = TeamArena(n_drones=2, physics_timestep_s=0.005,
                      obstacles=(Obstacle("box", (10.0, 0.0, 5.0), (2.0, 4.0, 10.0)),))
    physics = mjcf.Physics.from_mjcf_model(arena.mjcf_model)
    view_ids = [physics.bind(d.base).element_id for d in arena.drones]
    p = np.array([[0.0, 0.0, 5.0], [5.0, 0.0, 5.0]])  # drone 1 stands between 0 and the box
    fan = RayFan(n_rays=360, range_m=30.0)
    hits = fan.scan(physics, p, np.array(view_ids), np.array([True, True]))
    ahead = hits[0][np.abs(hits[0][:, 1]) < 1e-9]
    np.testing.assert_allclose(ahead[:, 0], [9.0], atol=1e-9)  # the face, not drone 1
    assert np.all(np.abs(hits[0][:, 2] - 5.0) < 1e-12)  # horizontal: the floor is not hit
    assert len(hits[1]) > 0
    none = fan.scan(physics, p, np.array(view_ids), np.array([False, True]))
    assert len(none[0]) == 0  # a failed drone senses nothing


def test_without_obstacles_the_guide_is_the_nominal_mission():
    m = Mission(start_m=(0.0, 0.0), altitude_m=10.0, waypoints_m=((50.0, 0.0), (50.0, 30.0)),
                speed_mps=2.0, depart_s=3.0)
    g = Guide(m, AvoidanceConfig())
    for k in range(1, 6001):
        t = k * 0.01
        g.advance(t, 0.01, np.zeros((1, 3)), 7.0)
        # Progress by steps of v dt is the same as the time parameterisation, up to round-off.
        np.testing.assert_allclose(g.leader(t).p_W, m.leader(t + 0.01).p_W, atol=1e-9)


@pytest.mark.slow
def test_without_obstacles_references_are_untouched():
    sc = dataclasses.replace(scenario.load("free"), duration_s=60.0)
    built = sim.build(sc)
    r = sim.execute(built)
    lead = r.trajectory.leader
    assert np.all(lead == 0)
    # The leader's reference is the mission's point (rate limits inactive on a smooth path).
    t = r.trajectory.t_s
    expected = np.array([built.mission.leader(ti).p_W[0] for ti in t])
    err = np.linalg.norm(r.trajectory.p_ref_W[:, 0, :2] - expected[:, :2], axis=1)
    assert err[t > 9.0].max() < 0.05
    assert not any(e.kind == "rescue" for e in r.events)


def _obstacle_run(obstacles, duration=260.0, **safety):
    base = scenario.load("obstacle")
    sc = dataclasses.replace(base, obstacles=tuple(obstacles), duration_s=duration,
                             safety=dataclasses.replace(base.safety, **safety))
    return sim.run(sc), sc


@pytest.fixture(scope="module")
def paper_run():
    return sim.run(scenario.load("obstacle")), scenario.load("obstacle")


@pytest.mark.slow
def test_paper_obstacle_scenario(paper_run):
    r, sc = paper_run
    team = r.metrics["team"]
    assert r.status == "completed" and team["mission_complete"]
    kinds = [e.kind for e in r.events]
    assert kinds.count("rescue") == 1 and kinds.count("rejoin") == 1
    assert team["min_obstacle_clearance_m"] >= sc.safety.clearance_m
    assert team["min_separation_m"] >= sc.safety.min_separation_m
    assert team["collisions"] == 0
    # A half circle of radius R replaces a chord 2R: overhead (pi - 2) R / L, plus what the
    # vehicle adds by overshooting the two 90 degree corners (allow 15 m in all).
    R = r.metrics["detours"][0]["radius_m"]
    ideal = (np.pi - 2) * R / 300.0
    assert 0.95 * ideal <= team["path_length_overhead"] <= ideal + 15.0 / 300.0
    assert team["time_off_path_s"] > 0.9 * np.pi * R / sc.mission.speed_mps - 10.0
    # The manoeuvre starts when the obstacle enters the 20 m safety zone.
    rescue = next(e for e in r.events if e.kind == "rescue")
    tr = r.trajectory
    k = int(np.searchsorted(tr.t_s, rescue.t_s))
    face = 150.0 - 10.0
    assert 20.0 - 3.0 < face - tr.p_W[k, :, 0].max() <= 20.0 + 0.5


@pytest.mark.slow
def test_obstacle_beside_the_path_needs_no_manoeuvre():
    r, sc = _obstacle_run([Obstacle("cylinder", (150.0, 40.0, 10.0), (5.0, 20.0))])
    assert r.status == "completed" and r.metrics["team"]["mission_complete"]
    assert not any(e.kind == "rescue" for e in r.events)
    assert r.metrics["team"]["min_obstacle_clearance_m"] >= sc.safety.clearance_m


@pytest.mark.slow
def test_obstacles_in_a_row_each_get_a_manoeuvre():
    r, sc = _obstacle_run([Obstacle("box", (100.0, 0.0, 10.0), (10.0, 20.0, 20.0)),
                           Obstacle("box", (220.0, -5.0, 10.0), (15.0, 15.0, 20.0))])
    kinds = [e.kind for e in r.events]
    assert kinds.count("rescue") == 2 and kinds.count("rejoin") == 2
    assert r.status == "completed" and r.metrics["team"]["mission_complete"]
    assert r.metrics["team"]["min_obstacle_clearance_m"] >= sc.safety.clearance_m


@pytest.mark.slow
def test_obstacle_close_to_the_end():
    r, sc = _obstacle_run([Obstacle("box", (280.0, 0.0, 10.0), (10.0, 20.0, 20.0))])
    assert r.status == "completed" and r.metrics["team"]["mission_complete"]
    assert r.metrics["team"]["min_obstacle_clearance_m"] >= sc.safety.clearance_m


@pytest.mark.slow
def test_a_wall_ends_the_run_as_blocked_not_through_it():
    r, sc = _obstacle_run([Obstacle("box", (150.0, 0.0, 10.0), (5.0, 900.0, 20.0))])
    assert r.status == "blocked"
    assert "blocked" in r.message and "max_detour_m" in r.message
    assert r.metrics["team"]["collisions"] == 0
    assert r.metrics["team"]["min_obstacle_clearance_m"] >= sc.safety.clearance_m
    assert not r.metrics["team"]["mission_complete"]


@pytest.mark.slow
def test_avoidance_uses_only_what_the_rays_sense():
    """With the rangefinders switched off the team flies into the obstacle: the avoidance logic
    never reads the obstacle list."""
    built = sim.build(scenario.load("obstacle"), parts={"obstacle_sensor": NoObstacleSensor()})
    r = sim.execute(built)
    assert r.status == "collision"
    assert not any(e.kind == "rescue" for e in r.events)


@pytest.mark.slow
def test_recording_of_the_obstacle_run(tmp_path, paper_run):
    import subprocess
    import sys
    from pathlib import Path

    from rerun.chunk import RrdReader

    from mjquad.io.recording import write_rrd

    r, _ = paper_run
    out = write_rrd(r, tmp_path / "obstacle.rrd")
    paths = {c.entity_path for c in RrdReader(out).stream().to_chunks()}
    for p in ("/world/sensed", "/world/safety_zone", "/world/manoeuvres/0", "/world/links",
              "/world/obstacles/0", "/plots/separation_m"):
        assert p in paths
    rerun = Path(sys.executable).parent / "rerun"
    assert subprocess.run([str(rerun), "rrd", "verify", str(out)]).returncode == 0
