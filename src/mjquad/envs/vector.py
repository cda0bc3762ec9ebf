"""Many worlds on Gymnasium's vector API, stepped in threads.

:class:`ThreadVectorEnv` is Gymnasium's ``SyncVectorEnv`` (same batching, the same autoreset
modes, the same info merging) whose ``step`` runs each sub-environment's step in a thread pool.
MuJoCo releases the GIL inside its C calls (``mj_step`` and friends), so those overlap across
worlds; the Python of each control step (sensors, team logic, mixer, rotor model) does not.
``benchmarks/bench_envs.py`` measures what that buys.

``gymnasium.make_vec("mjquad/Hover-v0", num_envs=16)`` builds one through
:func:`make_vector_env` (each id's vector entry point).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from copy import deepcopy
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.vector.utils import concatenate, iterate

from mjquad import validate
from mjquad.envs.gym_env import MjquadEnv
from mjquad.envs.world import load_scenario
from mjquad.io.scenario import Scenario


class ThreadVectorEnv(SyncVectorEnv):
    """``SyncVectorEnv`` with the sub-environments' steps run in threads.

    Args:
        env_fns: Functions that each make one sub-environment.
        threads: Worker threads (default: min(number of envs, CPU count)); 1 steps them in turn.
        copy: Return copies of the batched observations.
        observation_mode: As for ``SyncVectorEnv``.
        autoreset_mode: As for ``SyncVectorEnv`` (``next_step`` by default).
    """

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], *, threads: int | None = None,
                 copy: bool = True, observation_mode: str = "same",
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP) -> None:
        super().__init__(env_fns, copy=copy, observation_mode=observation_mode,
                         autoreset_mode=autoreset_mode)
        self.threads = (min(self.num_envs, os.cpu_count() or 1) if threads is None
                        else validate.integer("threads", threads, lo=1))
        self.pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None

    def step(self, actions):
        """Steps every sub-environment (in threads) and batches the results."""
        per_env = list(iterate(self.action_space, actions))
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED:
            assert not np.any(self._autoreset_envs), f"{self._autoreset_envs=}"

        def work(i: int):
            env = self.envs[i]
            if mode == AutoresetMode.NEXT_STEP and self._autoreset_envs[i]:
                obs, info = env.reset()
                return obs, 0.0, False, False, info, None
            obs, reward, terminated, truncated, info = env.step(per_env[i])
            final = None
            if mode == AutoresetMode.SAME_STEP and (terminated or truncated):
                final = {"final_obs": obs, "final_info": info}
                obs, info = env.reset()
            return obs, reward, terminated, truncated, info, final

        if self.pool is None:
            results = [work(i) for i in range(self.num_envs)]
        else:
            results = list(self.pool.map(work, range(self.num_envs)))
        infos: dict[str, Any] = {}
        for i, (obs, reward, terminated, truncated, info, final) in enumerate(results):
            self._env_obs[i] = obs
            self._rewards[i] = reward
            self._terminations[i] = terminated
            self._truncations[i] = truncated
            if final is not None:
                infos = self._add_info(infos, final, i)
            infos = self._add_info(infos, info, i)
        self._observations = concatenate(self.single_observation_space, self._env_obs,
                                         self._observations)
        self._autoreset_envs = np.logical_or(self._terminations, self._truncations)
        return (deepcopy(self._observations) if self.copy else self._observations,
                np.copy(self._rewards), np.copy(self._terminations),
                np.copy(self._truncations), infos)

    def close_extras(self, **kwargs: Any) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True)
            self.pool = None
        super().close_extras(**kwargs)


def make_vector_env(num_envs: int, scenario: Scenario | str | Path = "hover", *,
                    threads: int | None = None, seed: int | None = None,
                    autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                    **env_kwargs: Any) -> ThreadVectorEnv:
    """``num_envs`` worlds of one scenario, stepped in threads.

    Sub-environment i starts, when reset without a seed, from seed ``seed + i`` (``seed``
    defaults to the scenario's), so the worlds differ; ``reset(seed=s)`` gives them s, s + 1, ...
    as Gymnasium's vector API does.

    Args:
        num_envs: Number of worlds (>= 1).
        scenario: A :class:`~mjquad.io.scenario.Scenario`, a built-in name or a TOML path.
        threads: Worker threads (see :class:`ThreadVectorEnv`).
        seed: Base seed of the unseeded first resets.
        autoreset_mode: Gymnasium's autoreset mode.
        **env_kwargs: Passed to each :class:`~mjquad.envs.gym_env.MjquadEnv`.

    Raises:
        ValueError: for ``num_envs < 1``.
    """
    if num_envs < 1:
        raise ValueError(f"num_envs = {num_envs!r}: must be >= 1")
    env_kwargs.pop("max_episode_steps", None)  # the scenario's duration is the time limit
    sc = load_scenario(scenario, env_kwargs.pop("duration_s", None))
    base = sc.seed if seed is None else int(seed)

    def maker(i: int) -> Callable[[], MjquadEnv]:
        return lambda: MjquadEnv(sc, seed=base + i, **env_kwargs)

    return ThreadVectorEnv([maker(i) for i in range(num_envs)], threads=threads,
                           autoreset_mode=autoreset_mode)
