"""Learning interfaces over the one simulator: Gymnasium, PettingZoo, a threaded vector form and
dm_env.

* :func:`make_dm_env` (dm_env, always available) and :class:`~mjquad.envs.world.World`, the
  core every interface views;
* with the ``rl`` extra (``pip install "mjquad[rl]"``): :class:`MjquadEnv` (Gymnasium, ids
  ``mjquad/<Scenario>-v0`` registered on import), :class:`MjquadParallelEnv` (PettingZoo, one
  agent per drone) and :class:`ThreadVectorEnv` / :func:`make_vector_env` (Gymnasium's vector
  API, worlds stepped in threads).
"""

from __future__ import annotations

from typing import Any

from mjquad.envs.actions import ACTION_MODES
from mjquad.envs.dm import DmEnv, make_dm_env
from mjquad.envs.render import RenderError
from mjquad.envs.rewards import REWARDS
from mjquad.envs.world import World

_LAZY = {
    "MjquadEnv": ("mjquad.envs.gym_env", "MjquadEnv"),
    "MjquadParallelEnv": ("mjquad.envs.pz_env", "MjquadParallelEnv"),
    "parallel_env": ("mjquad.envs.pz_env", "parallel_env"),
    "ThreadVectorEnv": ("mjquad.envs.vector", "ThreadVectorEnv"),
    "make_vector_env": ("mjquad.envs.vector", "make_vector_env"),
}

try:  # the ids exist whenever Gymnasium does
    from mjquad.envs.registration import register_all

    GYM_IDS = register_all()
except ImportError:  # gymnasium is in the optional "rl" extra
    GYM_IDS = []


def __getattr__(name: str) -> Any:
    """The Gymnasium and PettingZoo classes, imported on first use (optional extra)."""
    if name not in _LAZY:
        raise AttributeError(f"module 'mjquad.envs' has no attribute {name!r}")
    import importlib

    module, attr = _LAZY[name]
    try:
        return getattr(importlib.import_module(module), attr)
    except ImportError as e:
        raise ImportError(f"mjquad.envs.{name} needs the rl extra: pip install "
                          f"'mjquad[rl]' ({e})") from e


__all__ = ["ACTION_MODES", "REWARDS", "DmEnv", "GYM_IDS", "RenderError", "World",
           "make_dm_env", *_LAZY]
