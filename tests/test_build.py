"""World building: the fast path (one parsed vehicle tree copied per drone, the probe cached,
one compile) gives exactly the model of the plain path (the file parsed per drone), and builds
in one process do not share mutable state."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from dm_control import mjcf

from mjquad import sim
from mjquad.io import scenario
from mjquad.physics import vehicle_file
from mjquad.physics.arena import TeamArena
from mjquad.physics.vehicle import VehicleParams
from mjquad.resources import os4_model_path
from mjquad.state import Obstacle
from tests.util import fast_rotor_model


def numeric_fields(model: mujoco.MjModel) -> dict[str, object]:
    """Every array, size, name buffer and option of a compiled model, by name (copies)."""
    out: dict[str, object] = {}

    def walk(obj, prefix: str) -> None:
        for name in dir(obj):
            if name.startswith("_"):
                continue
            value = getattr(obj, name)
            if isinstance(value, np.ndarray):
                out[prefix + name] = value.copy()
            elif isinstance(value, (bool, int, float, bytes)):
                out[prefix + name] = value
            elif type(value).__name__ in ("MjOption", "MjVisual", "MjStatistic") or \
                    type(value).__module__.startswith("mujoco") and not callable(value):
                walk(value, prefix + name + ".")

    walk(model, "")
    return out


def assert_same_model(a: mujoco.MjModel, b: mujoco.MjModel) -> None:
    fa, fb = numeric_fields(a), numeric_fields(b)
    assert fa.keys() == fb.keys()
    assert len(fa) > 400  # every array attribute, not a handful
    for key, va in fa.items():
        vb = fb[key]
        if isinstance(va, np.ndarray):
            assert va.shape == vb.shape, key
            assert np.array_equal(va, vb, equal_nan=va.dtype.kind == "f"), key
        else:
            assert va == vb, key


def plain_model(sc: scenario.Scenario, **arena_kw) -> mujoco.MjModel:
    """The scenario's world built the plain way: the vehicle file parsed once per drone."""
    arena = TeamArena(n_drones=sc.team.size, physics_timestep_s=sc.physics.timestep_s,
                      obstacles=sc.obstacles, integrator=sc.physics.integrator,
                      cached_vehicle=False, **arena_kw)
    root = arena.mjcf_model
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())


@pytest.fixture
def three_with_obstacles() -> scenario.Scenario:
    sc = scenario.load("obstacle")
    return dataclasses.replace(
        sc, duration_s=1.0, obstacles=sc.obstacles + (
            Obstacle(shape="cylinder", center_m=(60.0, -20.0, 5.0), size_m=(3.0, 10.0)),),
        physics=dataclasses.replace(sc.physics, integrator="implicitfast"))


def test_fast_build_compiles_the_plain_model(three_with_obstacles):
    sc = three_with_obstacles
    built = sim.build(sc)
    built.env.reset()
    model = built.env.physics.model.ptr
    assert model.nbody == 1 + sc.team.size and model.nu == 8 * sc.team.size
    assert_same_model(model, plain_model(sc))


@pytest.mark.parametrize("visual_geoms", [False, True])
def test_fast_arena_compiles_the_plain_model(visual_geoms, tmp_path):
    path = fast_rotor_model(tmp_path, 2e-3)  # another file than the shipped one
    for model_path in (None, path):
        fast = TeamArena(n_drones=4, physics_timestep_s=0.002, visual_geoms=visual_geoms,
                         model_path=model_path)
        plain = TeamArena(n_drones=4, physics_timestep_s=0.002, visual_geoms=visual_geoms,
                          model_path=model_path, cached_vehicle=False)
        models = [mujoco.MjModel.from_xml_string(a.mjcf_model.to_xml_string())
                  for a in (fast, plain)]
        assert_same_model(*models)
    assert models[0].numeric("drone0/motor_time_constant_s").data[0] == 2e-3


def test_the_shipped_vehicle_takes_the_fast_path():
    # Not a speed claim: the flattened tree and the direct copy are the ones in use.
    p = os4_model_path()
    template = vehicle_file.template(str(p), p.stat().st_mtime_ns, False)
    assert template.flattened and template.copier.func is mjcf.from_xml_string
    assert template.root.find_all("default") == [template.root.default]


def test_probe_matches_the_plain_world(three_with_obstacles):
    sc = three_with_obstacles
    probe = sim.vehicle_probe(sc.physics.timestep_s, sc.physics.integrator)
    arena = TeamArena(n_drones=3, physics_timestep_s=sc.physics.timestep_s,
                      integrator=sc.physics.integrator, cached_vehicle=False)
    physics = mjcf.Physics.from_mjcf_model(arena.mjcf_model)
    model = physics.model.ptr
    for drone in arena.drones:
        ref = VehicleParams.from_physics(physics, drone)
        for field in dataclasses.fields(VehicleParams):
            np.testing.assert_array_equal(getattr(probe.params, field.name),
                                          getattr(ref, field.name), err_msg=field.name)
        body = model.body(drone.mjcf_model.model + "/").id
        assert probe.landed_height_m == sim.landed_height_m(model, body)
        assert probe.hull_radius_m == sim.hull_radius_m(model, body)
    # os4.xml's collision cylinder: half-height 0.059 m at z = 0.009 m, so the vehicle stands
    # with its origin 0.05 m above the floor.
    assert probe.landed_height_m == pytest.approx(0.05)
    # Tilted by theta, the cylinder (radius r, half-height h) reaches r cos(theta) +
    # h sin(theta) sideways, at most sqrt(r^2 + h^2): the hull the guidance keeps apart.
    r, h = physics.bind(arena.drones[0].mjcf_model.find("geom", "hull_collision")).size[:2]
    tilt = np.linspace(0.0, np.pi / 2, 91)
    assert probe.hull_radius_m == pytest.approx(np.hypot(r, h), abs=1e-12)
    assert np.all(r * np.cos(tilt) + h * np.sin(tilt) <= probe.hull_radius_m + 1e-12)


def test_builds_are_independent(three_with_obstacles):
    sc = three_with_obstacles
    first = sim.build(sc)
    # Mutate everything the first build handed out: its entities' MJCF and its parameters.
    drone = first.arena.drones[0]
    drone.mjcf_model.find("geom", "hull_collision").size = (1.0, 1.0)
    drone.mjcf_model.find("site", "rotor1").pos = (9.0, 9.0, 9.0)
    drone.mjcf_model.find("site", "rotor3").pos[0] = 9.0  # in place
    drone.drag_actuators[1].gear[5] = -3.0  # in place (after the transmission rewrite)
    drone.mjcf_model.find("numeric", "thrust_poly").data = (0.0, 0.0, 1.0, 1.0)
    drone.thrust_actuators[0].ctrlrange = (0.0, 99.0)
    first.parts.params.rotor_pos_B[:] = 7.0
    first.parts.params.inertia_kgm2[:] = 7.0
    second = sim.build(sc)
    second.env.reset()
    assert_same_model(second.env.physics.model.ptr, plain_model(sc))
    assert not np.any(second.parts.params.rotor_pos_B == 7.0)
    assert second.parts.params.inertia_kgm2[0] == pytest.approx(7.5e-3)
    assert second.arena.drones[0].mjcf_model is not drone.mjcf_model


def test_copies_are_independent_of_their_template():
    p = os4_model_path()
    template = vehicle_file.template(str(p), p.stat().st_mtime_ns, False)
    before = template.root.to_xml_string()
    a, b = template.copy(), template.copy()
    a.model = "renamed"
    a.find("site", "rotor2").pos = (1.0, 2.0, 3.0)
    a.find("site", "rotor3").pos[:] = 4.0  # in place
    a.find("numeric", "rotor_radius_m").data[0] = 4.0
    a.find("actuator", "drag1").gear = (0, 0, 0, 0, 0, 5)
    a.find("geom", "hull_collision").remove()
    a.worldbody.add("site", name="extra")
    assert template.root.to_xml_string() == before == b.to_xml_string()
    assert template.copy().to_xml_string() == before
    # References inside a copy point into that copy.
    assert a.find("actuator", "thrust2").site is a.find("site", "rotor2")
    assert b.find("actuator", "thrust2").site is b.find("site", "rotor2")
    assert a.find("sensor", "gyro").site is a.find("site", "imu")
    assert a.find("site", "extra").root is a and b.find("site", "extra") is None


def test_the_environment_compiles_once_and_resets_repeatably(three_with_obstacles):
    built = sim.build(three_with_obstacles)
    model_before = built.env.physics.model.ptr
    built.env.reset()
    assert built.env.physics.model.ptr is model_before  # the first reset did not recompile
    q0 = built.env.physics.data.qpos.copy()
    for _ in range(5):
        built.env.step(np.zeros(0))
    built.env.reset()
    np.testing.assert_array_equal(built.env.physics.data.qpos, q0)


def test_team_view_indices_are_the_per_drone_bindings(three_with_obstacles):
    built = sim.build(three_with_obstacles)
    built.env.reset()
    physics, view = built.env.physics, built.task.view
    for i, d in enumerate(built.arena.drones):
        joint = physics.bind(d.root_joint)
        np.testing.assert_array_equal(view.qpos_idx[i], joint.qposadr + np.arange(7))
        np.testing.assert_array_equal(view.qvel_idx[i], joint.dofadr + np.arange(6))
        assert view.body_ids[i] == physics.bind(d.base).element_id
        np.testing.assert_array_equal(view.rotor_site_ids[i],
                                      physics.bind(d.rotor_sites).element_id)
        np.testing.assert_array_equal(view.thrust_ids[i],
                                      physics.bind(d.thrust_actuators).element_id)
        np.testing.assert_array_equal(view.drag_ids[i], physics.bind(d.drag_actuators).element_id)
        np.testing.assert_array_equal(
            view.geom_ids[i], np.flatnonzero(physics.model.geom_bodyid == view.body_ids[i]))


def test_defaults_the_flattening_cannot_carry_fall_back_to_the_plain_tree(tmp_path):
    # MuJoCo applies an actuator default written as <motor> to a <general> actuator too; the
    # flattening only carries same-tag defaults, so the check must catch it and keep the
    # class tree (still copied per drone, still the plain model).
    text = os4_model_path().read_text()
    text = text.replace('<general ctrlrange="0 11.317"/>', '<motor ctrlrange="0 11.317"/>')
    path = tmp_path / "os4_motor_default.xml"
    path.write_text(text)
    template = vehicle_file.template(str(path), path.stat().st_mtime_ns, False)
    assert not template.flattened
    fast = TeamArena(n_drones=3, physics_timestep_s=0.005, model_path=path)
    plain = TeamArena(n_drones=3, physics_timestep_s=0.005, model_path=path,
                      cached_vehicle=False)
    models = [mujoco.MjModel.from_xml_string(a.mjcf_model.to_xml_string())
              for a in (fast, plain)]
    assert_same_model(*models)
    assert models[0].actuator_ctrlrange[0, 1] == 11.317  # the default did apply
