"""Fly mjquad's learning environments with policies that train nothing.

    pip install "mjquad[rl]"
    python examples/random_policy.py [--seconds 5] [--frame hover.png]

1. Gymnasium, ``mjquad/Hover-v0`` in the thrust + body-rate mode, from the air: a random
   policy, then a scripted one (altitude PD on the observed target offset, level attitude),
   with their returns and how far each ended from the target.
2. PettingZoo, the ``free`` scenario's three drones, one random agent each, teammates known
   only through the radio.
3. dm_env, the same hover in U1..U4 with U1 = m g.
With ``--frame F.png`` (and a working ``MUJOCO_GL``, e.g. ``egl``) it also saves one frame.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import mjquad.envs  # noqa: F401 - registers the mjquad/... ids
from mjquad.envs import RenderError, make_dm_env, parallel_env
from mjquad.envs.observations import OWN_DIM, split


def scripted_hover(obs: np.ndarray, world) -> np.ndarray:
    """U1 from an altitude PD on the observed target offset, body rates that level the drone
    and hold the heading; returned normalised to the action box."""
    f = split(obs.reshape(world.n, -1))
    p = world.params
    m, g = p.mass_kg, p.gravity_mps2
    ez, vz = f["target_offset_W"][:, 2], f["v_W"][:, 2]
    tilt = np.cos(f["rpy_rad"][:, 0]) * np.cos(f["rpy_rad"][:, 1])
    u1 = m * (g + 2.0 * ez - 2.5 * vz) / np.maximum(tilt, 0.5)
    rates = -2.5 * f["rpy_rad"]
    rates[:, 2] = 2.5 * f["yaw_error_rad"]
    return world.mode.to_normalized(np.column_stack([u1, rates])).ravel()


def run_gym(seconds: float, policy: str) -> tuple[float, float, int]:
    env = gym.make("mjquad/Hover-v0", action="thrust_rates", start="air", duration_s=seconds)
    world = env.unwrapped.world
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    ret, steps, done = 0.0, 0, False
    while not done:
        a = env.action_space.sample() if policy == "random" else scripted_hover(obs, world)
        obs, r, term, trunc, info = env.step(a)
        ret, steps, done = ret + r, steps + 1, term or trunc
    err = float(np.linalg.norm(split(obs)["target_offset_W"]))
    print(f"  {policy:8s} policy: {steps:4d} steps, return {ret:8.1f}, status "
          f"{info['status']}, {err:.3f} m from the target")
    env.close()
    return ret, err, steps


def run_pettingzoo(seconds: float) -> None:
    env = parallel_env("free", action="thrust_rates", start="air", duration_s=seconds)
    obs, _ = env.reset(seed=0)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(i)
    returns = dict.fromkeys(env.possible_agents, 0.0)
    one = OneDrone(env.world)
    while env.agents:  # each agent: the scripted hover on its own block, plus random noise
        actions = {a: np.clip(scripted_hover(obs[a][:OWN_DIM], one)
                              + 0.1 * env.action_space(a).sample(), -1.0, 1.0)
                   for a in env.agents}
        obs, rew, term, trunc, infos = env.step(actions)
        for a, r in rew.items():
            returns[a] += r
    print("  returns " + ", ".join(f"{a} {r:.1f}" for a, r in returns.items())
          + f"; status {env.world.status}")
    env.close()


class OneDrone:
    """One drone's view of a team world for :func:`scripted_hover` (n, params, mode)."""

    def __init__(self, world) -> None:
        self.n, self.params, self.mode = 1, world.params, world.mode


def run_dm_env(seconds: float) -> None:
    env = make_dm_env("hover", action="u", start="air", duration_s=seconds)
    p = env.world.params
    ts = env.reset()
    z0 = ts.observation["p_W"][0, 2]
    while not ts.last():
        ts = env.step(np.array([[p.mass_kg * p.gravity_mps2, 0.0, 0.0, 0.0]]))
    print(f"  U1 = m g for {seconds:g} s: altitude {z0:.4f} -> "
          f"{ts.observation['p_W'][0, 2]:.4f} m (the ground effect's lift), discount "
          f"{ts.discount}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="episode length, s")
    ap.add_argument("--frame", help="save one rendered frame here (needs MUJOCO_GL)")
    args = ap.parse_args()
    print("Gymnasium mjquad/Hover-v0 (thrust + body rates, air start):")
    run_gym(args.seconds, "random")
    run_gym(args.seconds, "scripted")
    print("PettingZoo, free scenario (3 agents: scripted hover plus random perturbations):")
    run_pettingzoo(min(args.seconds, 2.0))
    print("dm_env, hover in U1..U4:")
    run_dm_env(min(args.seconds, 2.0))
    if args.frame:
        try:
            env = gym.make("mjquad/Hover-v0", render_mode="rgb_array", start="air")
        except RenderError as e:
            raise SystemExit(f"no frame: {e}") from None
        env.reset(seed=0)
        frame = env.render()
        try:
            import matplotlib.pyplot as plt
        except ImportError:
            np.save(args.frame + ".npy", frame)
            print(f"saved {args.frame}.npy (matplotlib is not installed)")
        else:
            plt.imsave(args.frame, frame)
            print(f"saved {args.frame} ({frame.shape[1]} x {frame.shape[0]})")


if __name__ == "__main__":
    main()
