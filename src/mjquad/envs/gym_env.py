"""Gymnasium environment: one agent commands a scenario's whole team.

Spaces (N drones, D = :data:`~mjquad.envs.observations.OWN_DIM` = 23):

* observation: Box (N * D,) float64, drone 0's block first, each block the fields of
  :data:`~mjquad.envs.observations.FIELDS` (measured position, velocity, attitude, gyro, rotor
  speeds, then the target offset, target velocity and yaw error), clipped to the box. A state
  that leaves the box ends the episode (terminated, status ``out_of_bounds``).
* action: Box (N * 4,) float64, drone 0's four values first. With ``normalize_actions=True``
  (the default) each value lies in [-1, 1] and maps affinely onto the mode's physical range;
  with False the box is that range (:mod:`mjquad.envs.actions`).

Reward: the mean over the team of each drone's default task reward (:mod:`~mjquad.envs.rewards`),
its terms (team means) in ``info["reward_terms"]``. ``terminated`` on a crash, collision,
divergence, blocked mission or out-of-bounds state; ``truncated`` at the scenario's duration.

Seeding: ``reset(seed=s)`` flies the episode with seed s (the same noise, radio and wind draws as
``mjquad simulate --seed s``); a later ``reset()`` draws its episode seed from the generator
that ``s`` seeded. An environment never seeded starts from ``seed`` (default: the scenario's),
so runs are reproducible unless asked otherwise. ``options`` are accepted and ignored.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mjquad import validate
from mjquad.envs import render as render_mod
from mjquad.envs.actions import as_action
from mjquad.envs.world import StepOutcome, World
from mjquad.io.scenario import Scenario


class MjquadEnv(gym.Env):
    """A scenario as a Gymnasium environment (single agent, the whole team).

    Args:
        scenario: A :class:`~mjquad.io.scenario.Scenario`, a built-in name (``hover``) or a
            TOML path.
        action: ``rpm``, ``thrust_rates`` or ``u`` (:mod:`mjquad.envs.actions`).
        reward: ``hover``, ``waypoint`` or ``formation``; None picks the scenario's task.
        start: ``ground`` or ``air`` (see :class:`~mjquad.envs.world.World`).
        duration_s: Episode length, s; None keeps the scenario's.
        normalize_actions: Actions in [-1, 1] (True) or in physical units (False).
        render_mode: None or ``"rgb_array"``.
        seed: Episode seed of the first reset when ``reset`` is given none (default: the
            scenario's seed).
        record: Keep trajectories (``env.unwrapped.world.result()``).
        render_size: (width, height) of rendered frames, pixels.
        **world_kwargs: Passed to :class:`~mjquad.envs.world.World` (``rate_bandwidth_radps``,
            ``max_rate_radps``).

    Raises:
        RenderError: for ``render_mode="rgb_array"`` without an OpenGL backend (one line naming
            the ``MUJOCO_GL`` values tried).
        ValueError: for an unknown render mode, action mode, reward or start.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, scenario: Scenario | str | Path = "hover", *, action: str = "rpm",
                 reward: str | None = None, start: str = "ground",
                 duration_s: float | None = None, normalize_actions: bool = True,
                 render_mode: str | None = None, seed: int | None = None,
                 record: bool = False, render_size: tuple[int, int] = (640, 480),
                 **world_kwargs: Any) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode = {render_mode!r}: must be None or 'rgb_array'")
        if not isinstance(normalize_actions, bool | np.bool_):
            raise TypeError(f"normalize_actions = {normalize_actions!r}: must be True or False")
        if render_mode == "rgb_array":
            render_mod.gl_context_class()  # fail here, in one line, not at the first frame
        self.world = World(scenario, action=action, reward=reward, start=start,
                           duration_s=duration_s, record=record, **world_kwargs)
        self.render_mode = render_mode
        size = tuple(render_size) if isinstance(render_size, tuple | list | np.ndarray) else ()
        if len(size) != 2 or not all(isinstance(v, int | np.integer) and not isinstance(v, bool)
                                     and v > 0 for v in size):
            raise ValueError(f"render_size = {render_size!r}: must be (width, height), two "
                             "integers > 0 pixels")
        self.render_size = (int(size[0]), int(size[1]))
        self.metadata = {**self.metadata,
                         "render_fps": int(round(1.0 / self.world.control_dt_s))}
        self.normalize_actions = normalize_actions
        w = self.world
        n = w.n
        self.observation_space = spaces.Box(np.tile(w.obs_low, n), np.tile(w.obs_high, n),
                                            dtype=np.float64)
        if normalize_actions:
            self.action_space = spaces.Box(-1.0, 1.0, (n * 4,), dtype=np.float64)
        else:
            self.action_space = spaces.Box(np.tile(w.mode.low, n), np.tile(w.mode.high, n),
                                           dtype=np.float64)
        self.default_seed = validate.integer("seed", w.scenario.seed if seed is None else seed,
                                             lo=0)
        self.episode_seed: int | None = None

    # ---------------------------------------------------------------------------- gymnasium

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None and self._np_random is None:
            seed = self.default_seed
        if seed is not None:
            seed = validate.integer("seed", seed, lo=0)
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict or None, got {options!r:.60}")
        super().reset(seed=seed)
        self.episode_seed = (int(seed) if seed is not None
                             else int(self.np_random.integers(0, 2**31 - 1)))
        obs = self.world.reset(self.episode_seed)
        return obs.ravel(), self._info(None)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        out = self.world.step(self.physical_action(action))
        return (out.obs.ravel(), float(out.reward.sum()) / self.world.n, bool(out.terminated),
                bool(out.truncated), self._info(out))

    def render(self) -> np.ndarray | None:
        """An RGB frame (height, width, 3) uint8 with ``render_mode="rgb_array"``, else None."""
        if self.render_mode != "rgb_array":
            return None
        return self.world.render(*self.render_size)

    def close(self) -> None:
        self.world.close()

    # ------------------------------------------------------------------------------ helpers

    def physical_action(self, action: np.ndarray) -> np.ndarray:
        """An action of this env's space -> (N, 4) in the mode's physical units."""
        n = self.world.n
        a = as_action(action, ((n * 4,), (n, 4)), "action").reshape(n, 4)
        return self.world.mode.to_physical(a) if self.normalize_actions else a

    def _info(self, out: StepOutcome | None) -> dict[str, Any]:
        w = self.world
        info: dict[str, Any] = {"t_s": w.time_s, "status": w.status, "seed": self.episode_seed,
                                "active": w.active}
        if out is not None:
            n = w.n
            info["reward_terms"] = {k: float(v.sum()) / n for k, v in out.terms.items()}
            info["message"] = out.message
        return info


def scenario_env(scenario: Scenario | str | Path | None = None, **kwargs: Any) -> MjquadEnv:
    """Entry point of ``mjquad/Scenario-v0``: a :class:`MjquadEnv` of the ``scenario=`` given
    (required: the id names no scenario of its own)."""
    if scenario is None:
        raise TypeError("mjquad/Scenario-v0 needs scenario= (a TOML path, a built-in name or a "
                        "Scenario); the built-ins also have their own ids, e.g. mjquad/Hover-v0")
    return MjquadEnv(scenario, **kwargs)
