"""Builds a scenario's world, task and composer Environment, runs it, returns a Result."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import mujoco
import numpy as np
from dm_control import composer
from dm_control.rl import control

from mjquad.control.backstepping import BacksteppingController
from mjquad.control.base import Controller
from mjquad.control.pid import PIDController
from mjquad.io import gains as gains_mod
from mjquad.io import metrics as metrics_mod
from mjquad.io.result import Result
from mjquad.io.scenario import Scenario, ScenarioError
from mjquad.physics import aero
from mjquad.physics.arena import TeamArena
from mjquad.physics.rotations import quat_from_euler_zyx
from mjquad.physics.sensors import SensorSuite
from mjquad.physics.vehicle import VehicleParams
from mjquad.physics.wind import ConstantWind, DrydenTurbulence, GustWind
from mjquad.state import TeamState
from mjquad.task import DivergenceError, TeamTask
from mjquad.team import formation
from mjquad.team.avoidance import AvoidanceConfig
from mjquad.team.comms import LinkConfig
from mjquad.team.leader_follower import LeaderFollower
from mjquad.team.mission import Mission
from mjquad.team.sensing import RayFan
from mjquad.team.slots import Plan


class UnsupportedError(ScenarioError):
    """A scenario asks for a capability this version does not have (named in the message)."""


@dataclass
class Built:
    """A ready-to-run simulation."""

    scenario: Scenario
    controller_name: str
    env: composer.Environment
    task: TeamTask
    arena: TeamArena
    mission: Mission
    offsets_W: np.ndarray
    hull_radius_m: float = 0.0


def initial_slots_B(sc: Scenario) -> np.ndarray:
    """Offset of each drone from the leader in the leader frame at the start, (N, 3) m.

    Drone ``team.leader`` takes slot 0 and the others the remaining slots in index order;
    ``custom`` offsets are given per drone (the leader's is subtracted).
    """
    t = sc.team
    custom = np.array(t.offsets_m, dtype=float) if t.offsets_m else None
    if t.formation == "custom":
        return custom - custom[t.leader]
    shape_slots = formation.slots(t.formation, t.size, t.spacing_m)
    out = np.zeros((t.size, 3))
    others = [i for i in range(t.size) if i != t.leader]
    out[others] = shape_slots[1:]
    return out


def landed_height_m(model: mujoco.MjModel, body_id: int) -> float:
    """Height of the body origin when the vehicle stands level on the floor (z = 0), m."""
    bottoms = []
    for g in np.flatnonzero(model.geom_bodyid == body_id):
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, model.geom_quat[g])
        R = R.reshape(3, 3)
        c, h = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        bottoms.append(model.geom_pos[g, 2] + (R @ c)[2] - np.abs(R[2]) @ h)
    return -float(min(bottoms)) if bottoms else 0.0


def hull_radius_m(model: mujoco.MjModel, body_id: int) -> float:
    """Horizontal radius of the vehicle's collision geoms about its CoM, m."""
    r = 0.0
    round_types = (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_SPHERE,
                   mujoco.mjtGeom.mjGEOM_CAPSULE)
    for g in np.flatnonzero(model.geom_bodyid == body_id):
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue
        centre = float(np.hypot(*model.geom_pos[g, :2]))
        upright = np.allclose(np.abs(model.geom_quat[g]), [1, 0, 0, 0])
        if model.geom_type[g] in round_types and upright:
            r = max(r, centre + float(model.geom_size[g, 0]))
        else:  # bounding sphere: conservative for any other shape or orientation
            r = max(r, centre + float(model.geom_rbound[g]))
    return r


def make_batched_controller(kind: str, rows: list, params: VehicleParams) -> Controller:
    """A controller with one gain set per drone (rows), for batched tuning."""
    if kind == "pid":
        return PIDController(params, rows)
    if kind == "backstepping":
        return BacksteppingController(params, rows)
    raise UnsupportedError(f"controller {kind!r} is not available in this version of mjquad")


def make_controller(kind: str, gains_name: str, params: VehicleParams) -> Controller:
    """The named controller with the named gains."""
    if kind == "pid":
        return PIDController(params, gains_mod.load("pid", gains_name))
    if kind == "backstepping":
        return BacksteppingController(params, gains_mod.load("backstepping", gains_name))
    raise UnsupportedError(f"controller {kind!r} is not available in this version of mjquad")


def build(sc: Scenario, *, controller: str | None = None, gains: str | None = None,
          seed: int | None = None, linear_transmission: bool = True) -> Built:
    """Builds the world, task and environment for a scenario.

    Args:
        sc: The scenario.
        controller: Overrides ``[controller] type``.
        gains: Overrides ``[controller] gains`` (preset name or TOML path).
        seed: Overrides the scenario's seed.
        linear_transmission: See :mod:`mjquad.physics.vehicle`.

    Raises:
        ScenarioError: for unsupported features; GainsError for a bad gain file.
    """
    kind = controller or sc.controller.type
    gains_name = gains or sc.controller.gains
    gains_mod.load(kind, gains_name)  # validate before building anything
    arena = TeamArena(n_drones=sc.team.size, physics_timestep_s=sc.physics.timestep_s,
                      obstacles=sc.obstacles, integrator=sc.physics.integrator,
                      linear_transmission=linear_transmission)
    m = sc.mission
    mission = Mission(start_m=m.start_m, altitude_m=m.altitude_m, waypoints_m=m.waypoints_m,
                      speed_mps=m.speed_mps, depart_s=m.depart_s,
                      yaw_rad=float(np.radians(m.yaw_deg)))
    n = sc.team.size
    plan = Plan(shape=sc.team.formation, spacing_m=sc.team.spacing_m,
                custom_m=initial_slots_B(sc) if sc.team.formation == "custom" else None,
                schedule=tuple((r.at_s, r.formation) for r in sc.reconfigure),
                max_speed_mps=sc.safety.max_speed_mps,
                separation_m=2.0 * sc.safety.min_separation_m)
    if plan.custom_m is not None:  # slot order: the leader first, then the others by index
        order = [sc.team.leader] + [i for i in range(n) if i != sc.team.leader]
        plan = dataclasses.replace(plan, custom_m=plan.custom_m[order])
    heading0 = (float(np.arctan2(mission.seg_dir[0][1], mission.seg_dir[0][0]))
                if len(mission.seg_dir) else float(np.radians(m.yaw_deg)))
    offsets = formation.rotate(initial_slots_B(sc), heading0)
    # Standing on the floor below the start of each slot, rotors at rest.
    probe = mujoco.MjModel.from_xml_string(arena.mjcf_model.to_xml_string(),
                                           arena.mjcf_model.get_assets())
    base_id = probe.body(arena.drones[0].mjcf_model.model + "/").id
    z0 = landed_height_m(probe, base_id) + 1e-4
    start = np.column_stack([np.broadcast_to(m.start_m, (n, 2)) + offsets[:, :2],
                             np.full(n, z0)])
    hull = hull_radius_m(probe, base_id)
    for k, ob in enumerate(sc.obstacles):
        inside = np.flatnonzero(metrics_mod.obstacle_distance(start, ob) <= hull)
        if inside.size:
            raise ScenarioError(f"{sc.source}: obstacles[{k}] = {ob.shape} at "
                                f"{list(ob.center_m)}: covers the start of drone(s) "
                                f"{inside.tolist()}")
    yaw = np.full(n, np.radians(m.yaw_deg))
    initial = TeamState(p_W=start, q_WB=quat_from_euler_zyx(np.column_stack(
        [np.zeros(n), np.zeros(n), yaw])), v_W=np.zeros((n, 3)), w_B=np.zeros((n, 3)))

    c = sc.comms
    s = sc.safety
    avoid = AvoidanceConfig(zone_radius_m=s.zone_radius_m, clearance_m=s.clearance_m,
                            shield_m=s.shield_m, hull_radius_m=hull,
                            max_detour_m=s.max_detour_m)
    reference = LeaderFollower(mission, plan, n, sc.team.leader,
                               LinkConfig(c.latency_s, c.loss, c.timeout_s),
                               sc.physics.control_timestep_s, avoidance=avoid)
    # Rays reach past the safety zone; 120 rays (3 deg) at 20 Hz.
    steps_per_scan = max(1, round(0.05 / sc.physics.control_timestep_s))
    sensor = (RayFan(n_rays=120, range_m=1.5 * s.zone_radius_m, every=steps_per_scan)
              if sc.obstacles else None)

    ph = sc.physics

    def aero_factory(params: VehicleParams) -> list:
        comps = []
        if ph.ground_effect:
            comps.append(aero.GroundEffect(params))
        if ph.body_drag:
            comps.append(aero.BodyDrag(params, air_density_kgpm3=ph.air_density_kgpm3))
        if ph.rotor_inertia:
            comps.append(aero.RotorInertia(params))
        return comps

    w = sc.wind
    wind = None
    if w.kind == "constant":
        wind = ConstantWind(w.speed_mps, w.direction)
    elif w.kind == "gusts":
        wind = GustWind(w.speed_mps, w.direction, period_s=w.period_s, duration_s=w.duration_s)
    elif w.kind == "turbulence":
        wind = DrydenTurbulence(w.speed_mps, w.direction, altitude_m=m.altitude_m)
    se = sc.sensors
    sensors = None
    if se.altitude_noise_std_m or se.gyro_noise_std_radps or any(se.gyro_bias_radps):
        def sensors(n: int, rng: np.random.Generator) -> SensorSuite:
            return SensorSuite(n, control_dt_s=ph.control_timestep_s,
                               altitude_noise_std_m=se.altitude_noise_std_m,
                               gyro_noise_std_radps=se.gyro_noise_std_radps,
                               gyro_bias_radps=se.gyro_bias_radps, rng=rng)

    task = TeamTask(
        arena, control_timestep_s=ph.control_timestep_s, reference=reference,
        initial_state=initial, controller=None,
        controller_factory=lambda params: make_controller(kind, gains_name, params),
        aero=aero_factory, wind=wind, failures=[(f.drone, f.at_s) for f in sc.failures],
        seed=sc.seed if seed is None else seed, sensor=sensor, sensors=sensors,
    )
    env = composer.Environment(
        # Half a control step below the duration, so float round-off cannot add a step.
        task, time_limit=sc.duration_s - 0.5 * ph.control_timestep_s,
        random_state=sc.seed if seed is None else seed,
        raise_exception_on_physics_error=True, strip_singleton_obs_buffer_dim=True,
    )
    return Built(sc, kind, env, task, arena, mission, offsets, hull)


def run(sc: Scenario, *, controller: str | None = None, gains: str | None = None,
        seed: int | None = None, linear_transmission: bool = True) -> Result:
    """Runs a scenario to its end (time limit or a terminal event) and returns the Result."""
    b = build(sc, controller=controller, gains=gains, seed=seed,
              linear_transmission=linear_transmission)
    return execute(b, seed=sc.seed if seed is None else seed)


def execute(b: Built, *, seed: int) -> Result:
    """Steps a built simulation from a fresh episode to the end."""
    b.env.reset()
    return execute_from_current(b, seed=seed)


def execute_from_current(b: Built, *, seed: int) -> Result:
    """Steps a built simulation from where it is to the end of its episode."""
    env, task = b.env, b.task
    status, message = "completed", ""
    no_action = np.zeros(0)
    wall0 = time.perf_counter()
    try:
        ts = env.step(no_action)
        while not ts.last():
            ts = env.step(no_action)
        status, message = task.status, task.message
    except (control.PhysicsError, DivergenceError) as e:
        status, message = "diverged", _divergence_message(env, task, e)
    wall = time.perf_counter() - wall0
    physics = env.physics
    steps = int(round(physics.data.time / physics.model.opt.timestep))
    result = Result(
        scenario=b.scenario.name, controller=b.controller_name, seed=seed, status=status,
        message=message, trajectory=task.log.freeze(), events=tuple(task.all_events()),
        obstacles=b.scenario.obstacles,
        roles=tuple("leader" if i == b.scenario.team.leader else "follower"
                    for i in range(b.scenario.team.size)),
        physics_steps=steps, physics_timestep_s=float(physics.model.opt.timestep),
        control_timestep_s=float(task.control_timestep), wall_time_s=wall,
        annotations={"sensed": list(task.sensed),
                     "detours": list(task._reference.mission.detours),
                     "zone_radius_m": b.scenario.safety.zone_radius_m},
        counters={"rotor_speed_saturations": task.rotors.speed_saturations,
                  "rotor_thrust_saturations": task.rotors.thrust_saturations,
                  "mixer_saturations": task.mixer.saturations},
    )
    from mjquad.io import metrics

    return metrics.attach(result, b)


def _divergence_message(env, task: TeamTask, err: Exception) -> str:
    """Names the drones whose state blew up, if any can be identified."""
    if isinstance(err, DivergenceError):
        return str(err)
    who = ""
    data = env.physics.data
    view = task.view
    # MuJoCo resets the state after a bad qacc/qvel/qpos, but keeps the index it failed at.
    for warning, index in ((mujoco.mjtWarning.mjWARN_BADQACC, view.qvel_idx),
                           (mujoco.mjtWarning.mjWARN_BADQVEL, view.qvel_idx),
                           (mujoco.mjtWarning.mjWARN_BADQPOS, view.qpos_idx)):
        w = data.warning[int(warning)]
        if w.number > 0:
            bad = np.flatnonzero(np.any(index == int(w.lastinfo), axis=1))
            if bad.size:
                who = f" (drone(s) {bad.tolist()})"
                break
    return f"t={env.physics.data.time:.3f} s: MuJoCo reported an invalid state{who}: " + \
        str(err).splitlines()[0]
