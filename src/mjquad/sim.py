"""Builds a scenario's world and every part in one place, runs it, returns a Result.

:func:`build` derives the vehicle parameters from the compiled model, builds each part of a
declared role (reference source, controller, aerodynamics, wind, sensors, obstacle sensor) and
hands them to the :class:`~mjquad.task.TeamTask`, as dm_control's locomotion tasks receive a
walker and an arena. :func:`execute` steps the composer Environment to the episode's end and
returns a :class:`~mjquad.io.result.Result`, plain data that the metrics and the recorders
consume.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from dm_control import composer, mjcf
from dm_control.rl import control

from mjquad.control import registry
from mjquad.control.base import Controller
from mjquad.io import gains as gains_mod
from mjquad.io import metrics as metrics_mod
from mjquad.io import scenario as scenario_mod
from mjquad.io import stream as stream_mod
from mjquad.io.result import Result, Route
from mjquad.io.scenario import Scenario, ScenarioError
from mjquad.io.stream import StreamConfig, StreamLog
from mjquad.parts import Episode, TeamParts
from mjquad.physics import aero
from mjquad.physics.aero import AeroComponent
from mjquad.physics.arena import TeamArena
from mjquad.physics.rotations import quat_from_euler_zyx
from mjquad.physics.sensors import MeasurementSensor, PerfectSensors, SensorSuite
from mjquad.physics.vehicle import VehicleParams
from mjquad.physics.wind import WIND_KINDS, WindField
from mjquad.state import TeamState
from mjquad.task import DivergenceError, TeamTask
from mjquad.team import formation
from mjquad.team.avoidance import AvoidanceConfig
from mjquad.team.comms import LinkConfig
from mjquad.team.leader_follower import LeaderFollower
from mjquad.team.mission import Mission
from mjquad.team.sensing import NoObstacleSensor, ObstacleSensor, RayFan
from mjquad.team.slots import Plan

#: Obstacle scans: 120 rays (3 deg) at 20 Hz, reaching 1.5 x past the safety zone.
RAYS, SCAN_PERIOD_S, RAY_REACH = 120, 0.05, 1.5


@dataclass
class Built:
    """A ready-to-run simulation.

    Attributes:
        scenario: The scenario it was built from.
        controller_name: The controller flown.
        env: The composer Environment (dm_env interface).
        task: The task inside it.
        arena: The world.
        parts: The built parts the task composes.
        episode: The episode's start (initial state, seed, failures).
        route: The nominal mission path.
        mission: The mission built from it (the leader's nominal reference).
        offsets_W: Each drone's initial offset from the leader, world frame, (N, 3) m.
        hull_radius_m: Horizontal radius of the collision hull, m.
    """

    scenario: Scenario
    controller_name: str
    env: composer.Environment
    task: TeamTask
    arena: TeamArena
    parts: TeamParts
    episode: Episode
    route: Route
    mission: Mission
    offsets_W: np.ndarray
    hull_radius_m: float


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


def compile_arena(arena: TeamArena) -> mjcf.Physics:
    """Compiles the arena's MJCF into a Physics (what the builder reads parameters from)."""
    return mjcf.Physics.from_mjcf_model(arena.mjcf_model)


def vehicle_params(physics: mjcf.Physics, arena: TeamArena) -> VehicleParams:
    """The team's vehicle parameters, read off the compiled model.

    Raises:
        ValueError: if the members are not the same vehicle.
    """
    drones = arena.drones
    params = VehicleParams.from_physics(physics, drones[0])
    for d in drones[1:]:
        if VehicleParams.from_physics(physics, d).mass_kg != params.mass_kg:
            raise ValueError("all team members must be the same vehicle")
    return params


def make_controller(kind: str, gains: str | Any, params: VehicleParams) -> Controller:
    """The named controller with a gain preset, a gain file, a gains object or one per drone."""
    if isinstance(gains, str):
        gains = gains_mod.load(kind, gains)
    return registry.make(kind, params, gains)


def aero_parts(params: VehicleParams, ph: scenario_mod.Physics) -> tuple[AeroComponent, ...]:
    """The aerodynamic components a ``[physics]`` section switches on."""
    comps: list[AeroComponent] = []
    if ph.ground_effect:
        comps.append(aero.GroundEffect(params))
    if ph.body_drag:
        comps.append(aero.BodyDrag(params, air_density_kgpm3=ph.air_density_kgpm3))
    if ph.rotor_inertia:
        comps.append(aero.RotorInertia(params))
    return tuple(comps)


def wind_part(sc: Scenario) -> WindField:
    """The ``[wind]`` section's field."""
    w = sc.wind
    return WIND_KINDS[w.kind](speed_mps=w.speed_mps, direction=w.direction,
                              period_s=w.period_s, duration_s=w.duration_s,
                              altitude_m=sc.mission.altitude_m)


def sensor_part(sc: Scenario) -> MeasurementSensor:
    """The ``[sensors]`` section's measurement model (the truth when every noise is zero)."""
    se = sc.sensors
    if se.altitude_noise_std_m or se.gyro_noise_std_radps or any(se.gyro_bias_radps):
        return SensorSuite(control_dt_s=sc.physics.control_timestep_s,
                           altitude_noise_std_m=se.altitude_noise_std_m,
                           gyro_noise_std_radps=se.gyro_noise_std_radps,
                           gyro_bias_radps=se.gyro_bias_radps)
    return PerfectSensors()


def obstacle_sensor_part(sc: Scenario) -> ObstacleSensor:
    """Ray fans when the scenario has obstacles, else none."""
    if not sc.obstacles:
        return NoObstacleSensor()
    every = max(1, round(SCAN_PERIOD_S / sc.physics.control_timestep_s))
    return RayFan(n_rays=RAYS, range_m=RAY_REACH * sc.safety.zone_radius_m, every=every)


def route_of(sc: Scenario) -> Route:
    """The scenario's nominal mission path."""
    m = sc.mission
    return Route(start_m=m.start_m, altitude_m=m.altitude_m, waypoints_m=m.waypoints_m,
                 speed_mps=m.speed_mps, depart_s=m.depart_s,
                 yaw_rad=float(np.radians(m.yaw_deg)))


def guidance_period_s(sc: Scenario) -> float:
    """Period of the guidance layer: ``physics.guidance_timestep_s``, or the control period."""
    return sc.physics.guidance_timestep_s or sc.physics.control_timestep_s


def reference_part(sc: Scenario, mission: Mission, hull_radius: float) -> LeaderFollower:
    """The team's leader-follower reference source (formation, radio, avoidance)."""
    n = sc.team.size
    plan = Plan(shape=sc.team.formation, spacing_m=sc.team.spacing_m,
                custom_m=initial_slots_B(sc) if sc.team.formation == "custom" else None,
                schedule=tuple((r.at_s, r.formation) for r in sc.reconfigure),
                max_speed_mps=sc.safety.max_speed_mps,
                separation_m=2.0 * sc.safety.min_separation_m)
    if plan.custom_m is not None:  # slot order: the leader first, then the others by index
        order = [sc.team.leader] + [i for i in range(n) if i != sc.team.leader]
        plan = dataclasses.replace(plan, custom_m=plan.custom_m[order])
    s, c = sc.safety, sc.comms
    avoid = AvoidanceConfig(zone_radius_m=s.zone_radius_m, clearance_m=s.clearance_m,
                            shield_m=s.shield_m, hull_radius_m=hull_radius,
                            max_detour_m=s.max_detour_m)
    return LeaderFollower(mission, plan, n, sc.team.leader,
                          LinkConfig(c.latency_s, c.loss, c.timeout_s),
                          guidance_period_s(sc), avoidance=avoid)


def build(sc: Scenario, *, controller: str | None = None, gains: str | None = None,
          seed: int | None = None, linear_transmission: bool = True,
          parts: Mapping[str, Any] | None = None) -> Built:
    """Builds the world, every part, the task and the environment for a scenario.

    Args:
        sc: The scenario.
        controller: Overrides ``[controller] type``.
        gains: Overrides ``[controller] gains`` (preset name or TOML path).
        seed: Overrides the scenario's seed.
        linear_transmission: See :mod:`mjquad.physics.vehicle`.
        parts: Replaces built parts by name (a field of :class:`~mjquad.parts.TeamParts`),
            e.g. ``{"obstacle_sensor": NoObstacleSensor()}`` for a blind team.

    Raises:
        ScenarioError: for an obstacle covering a start; GainsError for a bad gain file.
    """
    kind = controller or sc.controller.type
    gains_obj = gains_mod.load(kind, gains or sc.controller.gains)  # validate first
    seed = sc.seed if seed is None else seed
    arena = TeamArena(n_drones=sc.team.size, physics_timestep_s=sc.physics.timestep_s,
                      obstacles=sc.obstacles, integrator=sc.physics.integrator,
                      linear_transmission=linear_transmission)
    route = route_of(sc)
    mission = Mission(**dataclasses.asdict(route))
    n = sc.team.size
    heading0 = (float(np.arctan2(mission.seg_dir[0][1], mission.seg_dir[0][0]))
                if len(mission.seg_dir) else route.yaw_rad)
    offsets = formation.rotate(initial_slots_B(sc), heading0)
    # Parameters, hull and landed height from one vehicle compiled alone in the same world
    # options (every member is built from the same file): compiling the whole team here would
    # cost as much as the environment's own compile.
    probe_arena = TeamArena(n_drones=1, physics_timestep_s=sc.physics.timestep_s,
                            integrator=sc.physics.integrator,
                            linear_transmission=linear_transmission)
    physics = compile_arena(probe_arena)
    params = vehicle_params(physics, probe_arena)
    model = physics.model.ptr
    base_id = model.body(probe_arena.drones[0].mjcf_model.model + "/").id
    # Standing on the floor below the start of each slot, rotors at rest.
    z0 = landed_height_m(model, base_id) + 1e-4
    start = np.column_stack([np.broadcast_to(sc.mission.start_m, (n, 2)) + offsets[:, :2],
                             np.full(n, z0)])
    hull = hull_radius_m(model, base_id)
    for k, ob in enumerate(sc.obstacles):
        inside = np.flatnonzero(metrics_mod.obstacle_distance(start, ob) <= hull)
        if inside.size:
            raise ScenarioError(f"{sc.source}: obstacles[{k}] = {ob.shape} at "
                                f"{list(ob.center_m)}: covers the start of drone(s) "
                                f"{inside.tolist()}")
    yaw = np.full(n, route.yaw_rad)
    initial = TeamState(p_W=start, q_WB=quat_from_euler_zyx(np.column_stack(
        [np.zeros(n), np.zeros(n), yaw])), v_W=np.zeros((n, 3)), w_B=np.zeros((n, 3)))
    built_parts = TeamParts(
        params=params, reference=reference_part(sc, mission, hull),
        controller=registry.make(kind, params, gains_obj),
        aero=aero_parts(params, sc.physics), wind=wind_part(sc), sensors=sensor_part(sc),
        obstacle_sensor=obstacle_sensor_part(sc))
    if parts:
        built_parts = dataclasses.replace(built_parts, **parts)
    episode = Episode(initial_state=initial, seed=seed,
                      failures=tuple((f.drone, f.at_s) for f in sc.failures))
    task = TeamTask(arena, built_parts, episode,
                    control_timestep_s=sc.physics.control_timestep_s,
                    guidance_timestep_s=guidance_period_s(sc))
    env = composer.Environment(
        # Half a control step below the duration, so float round-off cannot add a step.
        task, time_limit=sc.duration_s - 0.5 * sc.physics.control_timestep_s,
        random_state=seed, raise_exception_on_physics_error=True,
        strip_singleton_obs_buffer_dim=True,
    )
    return Built(sc, kind, env, task, arena, built_parts, episode, route, mission, offsets,
                 hull)


def run(sc: Scenario, *, controller: str | None = None, gains: str | None = None,
        seed: int | None = None, linear_transmission: bool = True,
        stream: StreamConfig | None = None) -> Result:
    """Runs a scenario to its end (time limit or a terminal event) and returns the Result.

    With ``stream``, the run is streamed (see :func:`execute`); else every sample is kept.
    """
    return execute(build(sc, controller=controller, gains=gains, seed=seed,
                         linear_transmission=linear_transmission), stream=stream)


StopFn = Callable[[], object]  # falsy: go on; True or a reason ("SIGINT"): stop
ProgressFn = Callable[[float], None]  # receives the simulated time after each control step


def execute(b: Built, *, stream: StreamConfig | None = None, stop: StopFn | None = None,
            progress: ProgressFn | None = None) -> Result:
    """Steps a built simulation from a fresh episode to the end.

    Args:
        b: The built simulation.
        stream: Stream the run (:mod:`mjquad.io.stream`): metrics accumulated every control
            step, the ``.rrd`` written as it goes, a bounded decimated trajectory in the
            Result. Without it, every sample is kept and measured at the end.
        stop: Polled after every control step; a truthy value ends the run (``interrupted``).
        progress: Called after every control step with the simulated time, s.
    """
    if stream is None:
        b.env.reset()
    else:
        sc, cdt = b.scenario, float(b.task.control_timestep)
        previous = b.task.log_factory
        b.task.log_factory = stream_mod.log_factory(
            stream, scenario=sc, controller=b.controller_name, seed=b.episode.seed,
            route=b.route, initial_p_W=b.episode.initial_state.p_W,
            hull_radius_m=b.hull_radius_m, control_dt_s=cdt,
            gust_windows=b.parts.wind.gust_windows(sc.duration_s + cdt))
        try:
            b.env.reset()  # the task makes the episode's log here
        finally:
            b.task.log_factory = previous
    return execute_from_current(b, stop=stop, progress=progress)


def execute_from_current(b: Built, *, stop: StopFn | None = None,
                         progress: ProgressFn | None = None) -> Result:
    """Steps a built simulation from where it is to the end of its episode (see
    :func:`execute` for ``stop`` and ``progress``)."""
    env, task = b.env, b.task
    log = task.log
    streamed = isinstance(log, StreamLog)
    status, message = "completed", ""
    no_action = np.zeros(0)
    wall0 = time.perf_counter()
    try:
        ts = env.step(no_action)
        while True:
            t = float(env.physics.data.time)
            if streamed and task.sensed:  # hits go to the recording as they come
                log.sense(task.sensed)
                task.sensed.clear()
            if progress is not None:
                progress(t)
            if ts.last():
                status, message = task.status, task.message
                break
            why = stop() if stop is not None else None
            if why:
                status = "interrupted"
                message = f"t={t:.2f} s: interrupted" + (
                    f" by {why}" if isinstance(why, str) else "")
                break
            ts = env.step(no_action)
    except (control.PhysicsError, DivergenceError) as e:
        status, message = "diverged", _divergence_message(env, task, e)
    except BaseException:
        if streamed:
            log.close(None)  # what was recorded stays readable
        raise
    wall = time.perf_counter() - wall0
    result = result_of(b, status=status, message=message, wall_time_s=wall)
    return log.finish(result) if streamed else metrics_mod.attach(result)


def result_of(b: Built, *, status: str, message: str, wall_time_s: float) -> Result:
    """The Result of the episode the task has flown so far (plain data, no live objects);
    a streamed run's trajectory and sensed hits are the ones its log kept."""
    task, physics, sc = b.task, b.env.physics, b.scenario
    log = task.log
    trajectory = log.freeze()
    t_last = float(getattr(log, "t_last", trajectory.t_s[-1] if len(trajectory.t_s) else 0.0))
    sensed = tuple(getattr(log, "sensed", ())) + tuple(task.sensed)
    return Result(
        scenario=sc.name, controller=b.controller_name, seed=b.episode.seed, status=status,
        message=message, trajectory=trajectory, events=tuple(task.all_events()),
        obstacles=sc.obstacles,
        roles=tuple("leader" if i == sc.team.leader else "follower"
                    for i in range(sc.team.size)),
        physics_steps=int(round(physics.data.time / physics.model.opt.timestep)),
        physics_timestep_s=float(physics.model.opt.timestep),
        control_timestep_s=float(task.control_timestep), wall_time_s=wall_time_s,
        route=b.route, initial_p_W=np.array(b.episode.initial_state.p_W, dtype=float),
        hull_radius_m=b.hull_radius_m, zone_radius_m=sc.safety.zone_radius_m,
        gust_windows=(tuple(tuple(map(float, w)) for w in b.parts.wind.gust_windows(t_last))
                      if len(trajectory.t_s) else ()),
        detours=tuple(b.parts.reference.detours), sensed=sensed,
        counters={"rotor_speed_saturations": task.rotors.speed_saturations,
                  "rotor_thrust_saturations": task.rotors.thrust_saturations,
                  "mixer_saturations": task.mixer.saturations},
        sample_stride=int(getattr(log, "sample_stride", 1)),
    )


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
