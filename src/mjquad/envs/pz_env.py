"""PettingZoo ``ParallelEnv``: one agent per drone, teammates seen only through the radio.

Agents are ``drone0`` .. ``drone{N-1}``. Agent i acts on its own drone only, in the chosen
action mode (Box (4,), normalised to [-1, 1] by default), and observes Box
(OWN_DIM + (N - 1) * PEER_WIDTH,): its own block (:mod:`mjquad.envs.observations`: its measured
state and its reference) then, for every other drone in index order, what the radio delivered
(:mod:`mjquad.envs.radio`: relative position, velocity, message age, heard flag). No true state
of another drone enters an observation.

Each agent's reward is its own drone's default task reward, terms in
``infos[agent]["reward_terms"]``. An agent whose motors are cut (``[[failures]]``) is terminated
and leaves ``agents``; a crash, collision, divergence, blocked mission or out-of-bounds state
terminates every agent; the scenario's duration truncates every agent. Seeding as in the
Gymnasium environment: ``reset(seed=s)`` flies seed s; ``options`` are accepted and ignored.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from mjquad import validate
from mjquad.envs import render as render_mod
from mjquad.envs.actions import as_action
from mjquad.envs.observations import FIELDS
from mjquad.envs.radio import AgentRadio
from mjquad.envs.world import World
from mjquad.io.scenario import Scenario
from mjquad.team.comms import LinkConfig


class MjquadParallelEnv(ParallelEnv):
    """A scenario's team as a PettingZoo parallel environment.

    Args:
        scenario: A :class:`~mjquad.io.scenario.Scenario`, a built-in name or a TOML path.
        action: ``rpm``, ``thrust_rates`` or ``u``.
        reward: ``hover``, ``waypoint`` or ``formation``; None picks the scenario's task.
        start: ``ground`` or ``air``.
        duration_s: Episode length, s; None keeps the scenario's.
        normalize_actions: Actions in [-1, 1] (True) or in physical units (False).
        render_mode: None or ``"rgb_array"``.
        seed: Episode seed of the first unseeded reset (default: the scenario's).
        **world_kwargs: ``record``, ``rate_bandwidth_radps``, ``max_rate_radps``.
    """

    metadata = {"name": "mjquad_team_v0", "render_modes": ["rgb_array"], "render_fps": 100,
                "is_parallelizable": True}

    def __init__(self, scenario: Scenario | str | Path = "free", *, action: str = "rpm",
                 reward: str | None = None, start: str = "ground",
                 duration_s: float | None = None, normalize_actions: bool = True,
                 render_mode: str | None = None, seed: int | None = None,
                 **world_kwargs: Any) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}: must be None or 'rgb_array'")
        if not isinstance(normalize_actions, bool | np.bool_):
            raise TypeError(f"normalize_actions = {normalize_actions!r}: must be True or False")
        if render_mode == "rgb_array":
            render_mod.gl_context_class()
        self.world = w = World(scenario, action=action, reward=reward, start=start,
                               duration_s=duration_s, **world_kwargs)
        self.render_mode = render_mode
        self.normalize_actions = normalize_actions
        self.possible_agents = [f"drone{i}" for i in range(w.n)]
        self._known = frozenset(self.possible_agents)
        self.agents: list[str] = []
        c = w.scenario.comms
        self.radio = AgentRadio(w.n, LinkConfig(c.latency_s, c.loss, c.timeout_s),
                                w.control_dt_s, w.scenario.duration_s)
        bound = dict((name, b) for name, _, b in FIELDS)
        peer_lo, peer_hi = self.radio.bounds(bound["p_W"], bound["v_W"])
        self.obs_low = np.concatenate([w.obs_low, np.tile(peer_lo, w.n - 1)])
        self.obs_high = np.concatenate([w.obs_high, np.tile(peer_hi, w.n - 1)])
        self.default_seed = validate.integer("seed", w.scenario.seed if seed is None else seed,
                                             lo=0)
        self.rng: np.random.Generator | None = None
        self.episode_seed: int | None = None
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / w.control_dt_s))}
        self.observation_spaces = {a: spaces.Box(self.obs_low, self.obs_high, dtype=np.float64)
                                   for a in self.possible_agents}
        m = w.mode
        self.action_spaces = {a: (spaces.Box(-1.0, 1.0, (4,), dtype=np.float64)
                                  if normalize_actions
                                  else spaces.Box(m.low, m.high, dtype=np.float64))
                              for a in self.possible_agents}

    # ---------------------------------------------------------------------------- spaces

    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space (the same object on every call, as the API asks)."""
        return self.observation_spaces[self.possible_agents[self._index(agent)]]

    def action_space(self, agent: str) -> spaces.Box:
        """The agent's action space (the same object on every call)."""
        return self.action_spaces[self.possible_agents[self._index(agent)]]

    # ---------------------------------------------------------------------------- episode

    def reset(self, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        if seed is None and self.rng is None:
            seed = self.default_seed
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict or None, got {options!r:.60}")
        if seed is not None:
            seed = validate.integer("seed", seed, lo=0)
            self.rng = np.random.default_rng(seed)
            self.episode_seed = seed
        else:
            self.episode_seed = int(self.rng.integers(0, 2**31 - 1))
        w = self.world
        own = w.reset(self.episode_seed)
        m = w.measurement
        self.radio.reset(self.episode_seed, w.time_s, m.p_W, m.v_W)
        self.agents = list(self.possible_agents)
        obs = self._observations(own)
        return obs, {a: self._info(a, None) for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        w = self.world
        if not self.agents:
            raise RuntimeError("every agent is done: call reset() first")
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict of agent name -> action, got "
                             f"{type(actions).__name__}")
        known = self._known
        unknown = [k for k in actions if k not in known]
        if unknown:  # (an action for an agent already done is ignored, as PettingZoo does)
            raise ValueError(f"actions for unknown agent(s) {unknown!r} (agents: "
                             f"{self.possible_agents})")
        a = np.zeros((w.n, 4))
        for agent in self.agents:
            if agent not in actions:
                raise ValueError(f"no action for live agent {agent!r}")
            a[self._index(agent)] = as_action(actions[agent], ((4,),), f"action of {agent!r}")
        a = w.mode.to_physical(a) if self.normalize_actions else a
        out = w.step(a)
        m = w.measurement
        self.radio.exchange(w.time_s, m.p_W, m.v_W, out.active)
        live = list(self.agents)
        obs_all = self._observations(out.obs)
        obs, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for agent in live:
            i = self._index(agent)
            obs[agent] = obs_all[agent]
            rewards[agent] = float(out.reward[i])
            terms[agent] = bool(out.terminated or out.cut[i] or not out.active[i])
            truncs[agent] = bool(out.truncated and not terms[agent])
            infos[agent] = self._info(agent, out)
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos

    def render(self) -> np.ndarray | None:
        """An RGB frame of the team with ``render_mode="rgb_array"``, else None."""
        return self.world.render() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        self.world.close()

    def state(self) -> np.ndarray:
        """The global state: the true team state (N, 13) flattened (for centralised critics)."""
        s = self.world.state()
        return np.concatenate([s.p_W, s.q_WB, s.v_W, s.w_B], axis=1).ravel()

    # ---------------------------------------------------------------------------- helpers

    def _index(self, agent: str) -> int:
        try:
            return self.possible_agents.index(agent)
        except ValueError:
            raise KeyError(f"unknown agent {agent!r}: agents are {self.possible_agents}"
                           ) from None

    def _observations(self, own: np.ndarray) -> dict[str, np.ndarray]:
        w = self.world
        peers = self.radio.peers(w.time_s, w.measurement.p_W).reshape(w.n, -1)
        full = np.clip(np.concatenate([own, peers], axis=1), self.obs_low, self.obs_high)
        return {a: full[self._index(a)].copy() for a in self.agents}

    def _info(self, agent: str, out) -> dict[str, Any]:
        w = self.world
        info: dict[str, Any] = {"t_s": w.time_s, "status": w.status, "seed": self.episode_seed}
        if out is not None:
            i = self._index(agent)
            info["reward_terms"] = {k: float(v[i]) for k, v in out.terms.items()}
            info["message"] = out.message
        return info


def parallel_env(scenario: Scenario | str | Path = "free", **kwargs: Any) -> MjquadParallelEnv:
    """PettingZoo's conventional constructor name; see :class:`MjquadParallelEnv`."""
    return MjquadParallelEnv(scenario, **kwargs)

