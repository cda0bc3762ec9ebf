"""The public dm_env constructor: :func:`make_dm_env` over the same :class:`World`.

Specs (N drones):

* action: BoundedArray (N, 4) float64 in the mode's physical units, named after the mode;
* observation: a dict of the fields of :data:`~mjquad.envs.observations.FIELDS`, each
  (N, width) float64 (``yaw_error_rad`` (N,)), bounded like the Gymnasium box;
* reward: the team mean of the drones' default task rewards, float64; discount 0 when the
  episode ends in a failure, 1 otherwise (the scenario's duration truncates).

``step()`` on a fresh environment, or after the last step, starts a new episode (dm_env's
contract). The first episode uses ``seed`` (default: the scenario's); each later one draws
its seed from a generator seeded with it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import dm_env
import numpy as np
from dm_env import specs

from mjquad import validate
from mjquad.envs.observations import FIELDS, split
from mjquad.envs.world import World
from mjquad.io.scenario import Scenario


class DmEnv(dm_env.Environment):
    """A :class:`World` behind the dm_env interface.

    Args:
        world: The world to step.
        seed: Seed of the first episode; later episodes draw theirs from it.
    """

    def __init__(self, world: World, seed: int) -> None:
        self.world = world
        self.first_seed = int(seed)
        self.rng = np.random.default_rng(self.first_seed)
        self.episodes = 0
        self.needs_reset = True
        n = world.n
        lo, hi = split(world.obs_low), split(world.obs_high)
        self._obs_spec = {}
        for name, width, _ in FIELDS:
            shape = (n,) if width == 1 else (n, width)
            self._obs_spec[name] = specs.BoundedArray(
                shape, np.float64, np.broadcast_to(lo[name], shape).copy(),
                np.broadcast_to(hi[name], shape).copy(), name)
        m = world.mode
        self._action_spec = specs.BoundedArray((n, 4), np.float64, np.tile(m.low, (n, 1)),
                                               np.tile(m.high, (n, 1)), m.name)

    def reset(self) -> dm_env.TimeStep:
        seed = (self.first_seed if self.episodes == 0
                else int(self.rng.integers(0, 2**31 - 1)))
        self.episodes += 1
        self.needs_reset = False
        return dm_env.restart(self._named(self.world.reset(seed)))

    def step(self, action) -> dm_env.TimeStep:
        if self.needs_reset:
            return self.reset()
        out = self.world.step(action)  # (checked there: finite, (N, 4) or (N * 4,))
        obs, reward = self._named(out.obs), float(np.mean(out.reward))
        if out.terminated:
            self.needs_reset = True
            return dm_env.termination(reward, obs)
        if out.truncated:
            self.needs_reset = True
            return dm_env.truncation(reward, obs)
        return dm_env.transition(reward, obs)

    def observation_spec(self) -> dict[str, specs.BoundedArray]:
        return dict(self._obs_spec)

    def action_spec(self) -> specs.BoundedArray:
        return self._action_spec

    def reward_spec(self) -> specs.Array:
        return specs.Array((), np.float64, "reward")

    def close(self) -> None:
        self.world.close()

    @staticmethod
    def _named(obs: np.ndarray) -> dict[str, np.ndarray]:
        return {k: np.array(v, dtype=np.float64) for k, v in split(obs).items()}


def make_dm_env(scenario: Scenario | str | Path = "hover", action: str = "rpm", *,
                reward: str | None = None, start: str = "ground",
                duration_s: float | None = None, seed: int | None = None,
                record: bool = False, **world_kwargs: Any) -> DmEnv:
    """A dm_env environment flying a scenario with actions of one mode.

    Args:
        scenario: A :class:`~mjquad.io.scenario.Scenario`, a built-in name or a TOML path.
        action: ``rpm`` (rotor speed commands [RPM], (N, 4)), ``thrust_rates`` (U1 [N] and
            body rates [rad/s]) or ``u`` (U1 [N], U2..U4 [N m]).
        reward: ``hover``, ``waypoint`` or ``formation``; None picks the scenario's task.
        start: ``ground`` or ``air``.
        duration_s: Episode length, s; None keeps the scenario's.
        seed: Seed of the first episode (default: the scenario's).
        record: Keep trajectories (``env.world.result()``).
        **world_kwargs: ``rate_bandwidth_radps``, ``max_rate_radps``.

    Raises:
        ScenarioError: for an unknown scenario or a bad file (one line).
        ValueError: for an unknown action mode, reward or start.
    """
    world = World(scenario, action=action, reward=reward, start=start, duration_s=duration_s,
                  record=record, **world_kwargs)
    return DmEnv(world, validate.integer("seed", world.scenario.seed if seed is None else seed,
                                         lo=0))
