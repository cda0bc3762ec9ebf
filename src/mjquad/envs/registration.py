"""Gymnasium ids: ``mjquad/<Name>-v0`` for every built-in scenario (``mjquad/Hover-v0``,
``mjquad/Obstacle-v0``, ...) and ``mjquad/Scenario-v0`` for any scenario file
(``gymnasium.make("mjquad/Scenario-v0", scenario="path/to/file.toml")``).

Importing :mod:`mjquad.envs` registers them when Gymnasium is installed (the ``rl`` extra).
Every id has the threaded vector form as its vector entry point, so
``gymnasium.make_vec("mjquad/Hover-v0", num_envs=16)`` steps 16 worlds in threads.
"""

from __future__ import annotations

from mjquad.resources import scenario_dir

GENERIC_ID = "mjquad/Scenario-v0"
ENTRY_POINT = "mjquad.envs.gym_env:MjquadEnv"
GENERIC_ENTRY_POINT = "mjquad.envs.gym_env:scenario_env"  # (scenario= required)
VECTOR_ENTRY_POINT = "mjquad.envs.vector:make_vector_env"


def builtin_ids() -> dict[str, str]:
    """Gymnasium id -> built-in scenario name, e.g. ``"mjquad/Hover-v0": "hover"``."""
    names = sorted(p.stem for p in scenario_dir().glob("*.toml"))
    return {f"mjquad/{name.capitalize()}-v0": name for name in names}


def register_all() -> list[str]:
    """Registers every id that is not registered yet; returns the ids."""
    import gymnasium

    ids = builtin_ids()
    for env_id, name in ids.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=ENTRY_POINT,
                               vector_entry_point=VECTOR_ENTRY_POINT,
                               kwargs={"scenario": name}, nondeterministic=False)
    if GENERIC_ID not in gymnasium.registry:
        gymnasium.register(GENERIC_ID, entry_point=GENERIC_ENTRY_POINT,
                           vector_entry_point=VECTOR_ENTRY_POINT, nondeterministic=False)
    return [*ids, GENERIC_ID]
