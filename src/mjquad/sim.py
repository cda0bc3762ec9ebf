"""Builds a scenario's world and every part in one place, runs it, returns a Result.

:func:`build` derives the vehicle parameters from the compiled model, builds each part of a
declared role (reference source, controller, aerodynamics, wind, sensors, obstacle sensor) and
hands them to the :class:`~mjquad.task.TeamTask`, as dm_control's locomotion tasks receive a
walker and an arena. :func:`execute` steps the composer Environment to the episode's end and
returns a :class:`~mjquad.io.result.Result`, plain data that the metrics and the recorders
consume.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from dm_control import composer, mjcf
from dm_control.rl import control

from mjquad import validate
from mjquad.control import registry
from mjquad.factories import (  # noqa: F401  (re-exported: sim.make_controller etc.)
    aero_parts,
    guidance_period_s,
    initial_slots_B,
    make_controller,
    obstacle_sensor_part,
    reference_part,
    route_of,
    sensor_part,
    wind_part,
)
from mjquad.io import gains as gains_mod
from mjquad.io import metrics as metrics_mod
from mjquad.io import scenario_check
from mjquad.io import stream as stream_mod
from mjquad.io.result import Result, Route
from mjquad.io.scenario import Scenario, ScenarioError
from mjquad.io.stream import StreamConfig, StreamLog
from mjquad.parts import Episode, TeamParts
from mjquad.physics.arena import TeamArena
from mjquad.physics.mjcf_tree import gc_paused
from mjquad.physics.rotations import quat_from_euler_zyx
from mjquad.physics.stepping import LeanPhysics
from mjquad.physics.vehicle import VehicleParams
from mjquad.resources import os4_model_path
from mjquad.state import TeamState
from mjquad.task import DivergenceError, TeamTask
from mjquad.team import formation
from mjquad.team.mission import Mission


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
    """Horizontal reach of the vehicle's collision geoms about its CoM, m, at any attitude:
    each geom's offset plus its bounding sphere. A drone tilts in flight, and a cylinder of
    radius r and half-height h tilted by theta reaches r cos(theta) + h sin(theta) <=
    sqrt(r^2 + h^2) sideways, so the upright radius alone would understate the hull. (An
    earlier version meant to use r for upright round geoms, but its type test never matched
    MuJoCo's geom type codes, so every geom already took the bounding sphere; the numbers are
    unchanged.)"""
    r = 0.0
    for g in np.flatnonzero(model.geom_bodyid == body_id):
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue
        r = max(r, float(np.hypot(*model.geom_pos[g, :2])) + float(model.geom_rbound[g]))
    return r


class CompiledOnceEnvironment(composer.Environment):
    """A composer Environment that compiles the task's MJCF once, at construction.

    The task never edits the MJCF between episodes, so no reset recompiles it
    (``recompile_mjcf_every_episode=False``); and the first reset does not compile it a second
    time either, as the base class would (for 100 drones each compile is about 0.15 s of
    writing the tree out as XML). Everything else is composer's: the first reset still runs
    the episode hooks inside ``physics.reset_context()`` on the physics compiled here.
    The physics is a :class:`~mjquad.physics.stepping.LeanPhysics`: the same steps with less
    Python around each.
    """

    def __init__(self, task: composer.Task, **kwargs: Any) -> None:
        kwargs.setdefault("recompile_mjcf_every_episode", False)
        super().__init__(task, **kwargs)
        if not self._recompile_mjcf_every_episode:
            # The base class compiled in __init__ and would compile the same model again at the
            # first reset, after the initialize_episode_mjcf hooks, which TeamTask and its
            # entities do not define.
            self._mjcf_never_compiled = False

    def _recompile_physics(self) -> None:
        """composer's, with :class:`LeanPhysics` in place of ``mjcf.Physics``."""
        old = getattr(self, "_physics", None)
        if old:
            old.free()
        self._physics = LeanPhysics.from_mjcf_model(self._task.root_entity.mjcf_model)
        self._physics.legacy_step = self._legacy_step


def compile_arena(arena: TeamArena) -> mjcf.Physics:
    """Compiles the arena's MJCF into a Physics (what the builder reads parameters from, and
    what batched tuning steps: a :class:`LeanPhysics`)."""
    return LeanPhysics.from_mjcf_model(arena.mjcf_model)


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


@dataclass(frozen=True)
class VehicleProbe:
    """What the builder reads off one vehicle compiled alone in the world's options.

    Attributes:
        params: The vehicle parameters.
        landed_height_m: Height of the body origin standing level on the floor, m.
        hull_radius_m: Horizontal radius of the collision hull, m.
    """

    params: VehicleParams
    landed_height_m: float
    hull_radius_m: float


def vehicle_probe(timestep_s: float, integrator: str,
                  linear_transmission: bool = True) -> VehicleProbe:
    """Parameters, landed height and hull of the shipped vehicle in these world options.

    Every team member is built from the same file, so one vehicle compiled alone in a probe
    arena says it all (compiling the whole team here would cost as much as the environment's
    own compile). The probe is compiled once per process for each (timestep, integrator,
    transmission) and version of the vehicle file; each call returns its own copy.
    """
    path = os4_model_path()
    probe = _vehicle_probe_cached(float(timestep_s), str(integrator), bool(linear_transmission),
                                  str(path), path.stat().st_mtime_ns)
    return copy.deepcopy(probe)


@functools.lru_cache(maxsize=32)
def _vehicle_probe_cached(timestep_s: float, integrator: str, linear_transmission: bool,
                          path: str, mtime_ns: int) -> VehicleProbe:
    arena = TeamArena(n_drones=1, physics_timestep_s=timestep_s, integrator=integrator,
                      linear_transmission=linear_transmission, model_path=path)
    physics = compile_arena(arena)
    model = physics.model.ptr
    base_id = model.body(arena.drones[0].mjcf_model.model + "/").id
    return VehicleProbe(params=vehicle_params(physics, arena),
                        landed_height_m=landed_height_m(model, base_id),
                        hull_radius_m=hull_radius_m(model, base_id))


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
    sc = scenario_check.check(sc)  # (a Scenario changed in code: its values checked here)
    if gains is not None and not isinstance(gains, str | Path):
        raise TypeError(f"gains must be a preset name or a TOML path, got "
                        f"{type(gains).__name__} {gains!r:.60}")
    kind = controller or sc.controller.type
    gains_obj = gains_mod.load(kind, gains or sc.controller.gains)  # validate first
    seed = sc.seed if seed is None else scenario_check.check_seed(seed)
    arena = TeamArena(n_drones=sc.team.size, physics_timestep_s=sc.physics.timestep_s,
                      obstacles=sc.obstacles, integrator=sc.physics.integrator,
                      linear_transmission=linear_transmission)
    route = route_of(sc)
    mission = Mission(**dataclasses.asdict(route))
    n = sc.team.size
    heading0 = (float(np.arctan2(mission.seg_dir[0][1], mission.seg_dir[0][0]))
                if len(mission.seg_dir) else route.yaw_rad)
    offsets = formation.rotate(initial_slots_B(sc), heading0)
    probe = vehicle_probe(sc.physics.timestep_s, sc.physics.integrator, linear_transmission)
    params, hull = probe.params, probe.hull_radius_m
    # Standing on the floor below the start of each slot, rotors at rest.
    z0 = probe.landed_height_m + 1e-4
    start = np.column_stack([np.broadcast_to(sc.mission.start_m, (n, 2)) + offsets[:, :2],
                             np.full(n, z0)])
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
    with gc_paused():  # writing a large world out as XML: see gc_paused
        env = CompiledOnceEnvironment(
            # Half a control step below the duration, so float round-off cannot add a step.
            task, time_limit=sc.duration_s - 0.5 * sc.physics.control_timestep_s,
            random_state=seed, raise_exception_on_physics_error=True,
            strip_singleton_obs_buffer_dim=True,
        )
    return Built(sc, kind, env, task, arena, built_parts, episode, route, mission, offsets,
                 hull)


def reseed(b: Built, seed: int) -> Built:
    """The same world for another seed: the compiled model, Environment, task and parts are
    kept, and the next episode draws its noise, wind, radio losses and gusts from ``seed``
    (every part takes its random stream at reset). A sweep over seeds builds once: a
    100-drone world is built in about 0.65 s, a 10 s flight of it takes about 0.4 s.

    Returns:
        A Built that shares ``b``'s live objects (``b`` itself is then stale: its episode
        names the old seed).
    """
    episode = dataclasses.replace(b.episode, seed=validate.integer("seed", seed, lo=0))
    b.task.set_episode(episode=episode)
    return dataclasses.replace(b, episode=episode)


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
    if stream is not None and not isinstance(stream, StreamConfig):
        raise TypeError(f"stream must be a StreamConfig or None, got {type(stream).__name__} "
                        f"{stream!r:.60}")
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
            if streamed and task.sensed:  # hits go to the recording as they come
                log.sense(task.sensed)
                task.sensed.clear()
            if progress is not None:
                progress(float(env.physics.data.time))
            if ts.last():
                status, message = task.status, task.message
                break
            why = stop() if stop is not None else None
            if why:
                t = float(env.physics.data.time)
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
