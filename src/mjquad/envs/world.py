"""The one simulation behind every learning interface: a built scenario stepped by actions.

:class:`World` builds the scenario with :func:`mjquad.sim.build` (the same world, parts and
composer Environment as ``mjquad simulate``), replaces the controller by the action path of the
chosen mode, wraps the sensors and the reference source so that the agent observes exactly what
a controller would (:mod:`mjquad.envs.observations`), and scores each step with the task's
default reward (:mod:`mjquad.envs.rewards`). The Gymnasium, PettingZoo and dm_env classes are
thin views of it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from dm_control.rl import control

from mjquad import sim, validate
from mjquad.envs import actions as actions_mod
from mjquad.envs.actions import as_action
from mjquad.envs.observations import (
    OWN_DIM,
    ObservedSensors,
    RecordedReference,
    first_outside,
    own_block,
    own_bounds,
)
from mjquad.envs.render import OffscreenRenderer, team_camera
from mjquad.envs.rewards import Reward, RewardInput, default_task
from mjquad.io import scenario as scenario_mod
from mjquad.io.log import TrajectoryLog
from mjquad.io.result import Result
from mjquad.io.scenario import Scenario
from mjquad.state import Measurement, TeamState
from mjquad.task import DivergenceError

STARTS = ("ground", "air")
#: Statuses that end an episode as a failure (terminated, with the crash term).
FAILED = ("collision", "crashed", "diverged", "blocked", "out_of_bounds")


class NullLog(TrajectoryLog):
    """A sample log that keeps nothing (learning runs need no trajectory)."""

    def append(self, *args, **kwargs) -> None:  # noqa: D102 - see TrajectoryLog.append
        return None


@dataclass(frozen=True)
class StepOutcome:
    """What one control step produced.

    Attributes:
        obs: Each drone's observation block, (N, OWN_DIM), clipped to its bounds.
        terms: Reward terms per drone, name -> (N,).
        reward: Each drone's reward (the sum of its terms), (N,).
        terminated: The run ended in a failure (see :data:`FAILED`).
        truncated: The run reached the scenario's duration.
        status: ``running``, ``completed`` (time limit) or one of :data:`FAILED`.
        message: Why the run ended (empty while it runs).
        active: Drones still flying after the step, (N,) bool.
        cut: Drones whose motors were cut (``[[failures]]``) during this step, (N,) bool.
    """

    obs: np.ndarray
    terms: dict[str, np.ndarray]
    reward: np.ndarray
    terminated: bool
    truncated: bool
    status: str
    message: str
    active: np.ndarray
    cut: np.ndarray


def load_scenario(scenario: Scenario | str | Path, duration_s: float | None = None) -> Scenario:
    """A scenario object, a built-in name or a TOML path, with an optional shorter duration.

    Raises:
        ScenarioError: for an unknown name or a bad file (one line naming file, key, value).
        ValueError: for a non-positive ``duration_s``.
    """
    if not isinstance(scenario, Scenario | str | Path):
        raise TypeError(f"scenario must be a Scenario, a built-in name or a TOML path, got "
                        f"{type(scenario).__name__} {scenario!r:.60}")
    sc = scenario if isinstance(scenario, Scenario) else scenario_mod.load(scenario)
    if duration_s is not None:
        duration_s = validate.number("duration_s", duration_s, above=0.0)
        if duration_s > scenario_mod.MAX_DURATION_S:
            raise ValueError(f"duration_s = {duration_s!r}: must be <= "
                             f"{scenario_mod.MAX_DURATION_S:.0f} s (one day of simulated time)")
        sc = dataclasses.replace(sc, duration_s=duration_s)
    return sc


class World:
    """A scenario's team flown by actions, one control step at a time.

    Args:
        scenario: A :class:`~mjquad.io.scenario.Scenario`, a built-in name or a TOML path.
        action: Action mode, one of :data:`~mjquad.envs.actions.ACTION_MODES`.
        reward: Default reward of a task (``hover``, ``waypoint``, ``formation``); None picks
            it from the scenario (:func:`~mjquad.envs.rewards.default_task`).
        start: ``ground`` (the scenario's start, standing on the floor, rotors at rest) or
            ``air`` (the same positions at the mission altitude, level, rotors at hover speed;
            a start inside an obstacle ends the first step as a collision).
        duration_s: Episode length, s; None keeps the scenario's ``duration_s``.
        record: Keep the trajectory, for :meth:`result` (metrics, ``.rrd`` recordings).
        rate_bandwidth_radps: Rate loop bandwidth of ``thrust_rates``, rad/s.
        max_rate_radps: Body-rate bounds of ``thrust_rates`` (roll, pitch, yaw), rad/s.

    Raises:
        ValueError: for an unknown action mode, reward or start, naming the value.
    """

    def __init__(self, scenario: Scenario | str | Path, *, action: str = "rpm",
                 reward: str | None = None, start: str = "ground",
                 duration_s: float | None = None, record: bool = False,
                 rate_bandwidth_radps: float = 10.0,
                 max_rate_radps: tuple[float, float, float] = actions_mod.MAX_RATE_RADPS
                 ) -> None:
        if not isinstance(record, bool | np.bool_):
            raise TypeError(f"record = {record!r}: must be True or False")
        if start not in STARTS:
            raise ValueError(f"start = {start!r}: must be one of {', '.join(STARTS)}")
        if action not in actions_mod.ACTION_MODES:  # before the (slower) build
            raise ValueError(f"action = {action!r}: must be one of "
                             f"{', '.join(actions_mod.ACTION_MODES)}")
        sc = load_scenario(scenario, duration_s)
        self.scenario = sc
        self.reward = Reward(reward or default_task(sc))
        self.sensors = ObservedSensors(sim.sensor_part(sc))
        self.built = sim.build(sc, parts={"controller": None, "sensors": self.sensors})
        self.task = self.built.task
        self.env = self.built.env
        self.params = self.built.parts.params
        self.n = self.task.n
        self.mode = actions_mod.make_mode(action, self.params, max_rate_radps=max_rate_radps)
        self.reference = RecordedReference(self.built.parts.reference, sc.mission.altitude_m,
                                           self.built.route.yaw_rad)
        self.controller = None
        if action != "rpm":
            loop = actions_mod.RateLoop(self.params, bandwidth_radps=rate_bandwidth_radps,
                                        rotor_inertia=sc.physics.rotor_inertia)
            self.controller = actions_mod.ActionController(action, self.params, loop)
        self.task.set_episode(reference=self.reference, controller=self.controller)
        episode = self.built.episode
        if start == "air":
            s = episode.initial_state
            p = np.array(s.p_W, dtype=float)
            p[:, 2] = sc.mission.altitude_m
            episode = dataclasses.replace(
                episode, initial_rotor_rpm="hover",
                initial_state=TeamState(p, s.q_WB.copy(), np.zeros((self.n, 3)),
                                        np.zeros((self.n, 3))))
        self.episode = episode
        self.record = record
        if not record:
            self.task.log_factory = NullLog
        self.obs_low, self.obs_high = own_bounds(self.params.speed_range_rpm)
        self.seed = sc.seed
        self.status, self.message = "unset", ""
        self.measurement: Measurement | None = None
        self.renderer: OffscreenRenderer | None = None
        self.steps = 0

    # ------------------------------------------------------------------------------ episode

    @property
    def control_dt_s(self) -> float:
        """Control period, s (one step of the environment)."""
        return float(self.task.control_timestep)

    @property
    def time_s(self) -> float:
        """Simulation time, s."""
        return float(self.env.physics.data.time)

    @property
    def max_steps(self) -> int:
        """Control steps in a full episode."""
        return int(round(self.scenario.duration_s / self.control_dt_s))

    @property
    def done(self) -> bool:
        """The episode has ended (reset before stepping again)."""
        return self.status != "running"

    @property
    def active(self) -> np.ndarray:
        """Drones still flying, (N,) bool."""
        return self.task.active.copy()

    def state(self) -> TeamState:
        """The true team state now."""
        return self.task.view.state(self.env.physics)

    def reset(self, seed: int) -> np.ndarray:
        """Starts an episode whose random draws (noise, radio, wind) come from ``seed``.

        Returns:
            Each drone's observation block, (N, OWN_DIM).
        """
        self.seed = validate.integer("seed", seed, lo=0)
        self.task.set_episode(episode=dataclasses.replace(self.episode, seed=self.seed))
        self.env.reset()
        self.status, self.message = "running", ""
        self.steps = 0
        obs, _ = self.observe()
        return obs

    def observe(self) -> tuple[np.ndarray, str]:
        """Each drone's observation block now (clipped to its bounds), and which value left
        them (empty when none did). The measurement is the one the next control step uses."""
        self.measurement = self.sensors.observe(self.state(), self.task.rotors.speed_rpm)
        raw = own_block(self.measurement, self.reference.last)
        if np.all(raw >= self.obs_low) and np.all(raw <= self.obs_high):  # NaN fails too
            return raw, ""
        outside = first_outside(raw, self.obs_low, self.obs_high)
        return np.clip(np.nan_to_num(raw, nan=0.0), self.obs_low, self.obs_high), outside

    def step(self, action: np.ndarray) -> StepOutcome:
        """Applies one action per drone, in the mode's physical units, for one control step.

        Args:
            action: (N, 4) or (N * 4,), clipped to the mode's box.

        Raises:
            RuntimeError: if the episode has ended (or was never started).
            ValueError: for an action of the wrong size.
        """
        if self.done:
            raise RuntimeError(f"the episode has ended ({self.status}): call reset() first")
        a = self.mode.clip(as_action(action, ((self.n, 4), (self.n * 4,))))
        before = self.task.active.copy()
        env_action = a.ravel()
        if self.controller is not None:
            self.controller.latest = a
            env_action = np.zeros(0)
        last = False
        try:
            last = self.env.step(env_action).last()
            status, message = self.task.status, self.task.message
        except (control.PhysicsError, DivergenceError) as e:
            status, message = "diverged", str(e).splitlines()[0]
        self.steps += 1
        obs, outside = self.observe()
        if status == "completed" and outside:
            status, message = "out_of_bounds", f"t={self.time_s:.2f} s: {outside}"
        failed = status in FAILED
        truncated = not failed and last
        after = self.task.active.copy()
        state = self.state()
        tele = self.reference.telemetry()
        terms = self.reward.terms(RewardInput(
            state=state, ref=self.reference.last,
            slot_W=np.asarray(tele.get("slot_W", self.reference.last.p_W), dtype=float),
            leader=int(tele.get("leader", 0)), active=after | (before & failed),
            failed=failed, min_separation_m=self.scenario.safety.min_separation_m))
        reward = sum(terms.values())
        self.status = status if (failed or truncated) else "running"
        if truncated:
            self.status = "completed"
        self.message = message
        return StepOutcome(obs=obs, terms=terms, reward=reward, terminated=failed,
                           truncated=truncated, status=self.status, message=message,
                           active=after, cut=before & ~after & ~failed)

    # ------------------------------------------------------------------------------ outputs

    def render(self, width: int = 640, height: int = 480) -> np.ndarray:
        """An RGB frame of the team, (height, width, 3) uint8.

        Raises:
            RenderError: when no OpenGL backend is available (the message names MUJOCO_GL).
        """
        if self.renderer is None or (self.renderer.width, self.renderer.height) != (width,
                                                                                   height):
            self.close()
            self.renderer = OffscreenRenderer(self.env.physics.model.ptr, width, height)
        lookat, distance = team_camera(self.state().p_W)
        return self.renderer.render(self.env.physics.data.ptr, lookat, distance)

    def result(self) -> Result:
        """The episode so far as a :class:`~mjquad.io.result.Result` (metrics, recordings).

        Raises:
            RuntimeError: if the world was made with ``record=False``.
        """
        if not self.record:
            raise RuntimeError("result() needs a world made with record=True")
        from mjquad.io import metrics

        status = "completed" if self.status in ("running", "completed") else self.status
        return metrics.attach(sim.result_of(self.built, status=status, message=self.message,
                                            wall_time_s=0.0))

    def close(self) -> None:
        """Frees the renderer, if one was made."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None


__all__ = ["OWN_DIM", "World", "StepOutcome", "load_scenario", "NullLog", "FAILED", "STARTS"]
