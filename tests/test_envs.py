"""The learning interfaces: Gymnasium's and dm_env's own checkers, registration, seeding,
the threaded vector form, rendering and the one-line errors. Short episodes (<= 1 s)."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap
import tomllib
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the rl extra (gymnasium) is not installed")

from absl.testing import absltest  # noqa: E402
from dm_env import test_utils  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import mjquad.envs as envs  # noqa: E402
from mjquad import sim  # noqa: E402
from mjquad.envs import RenderError, make_dm_env  # noqa: E402
from mjquad.envs.gym_env import MjquadEnv  # noqa: E402
from mjquad.envs.observations import OWN_DIM, split  # noqa: E402
from mjquad.envs.vector import ThreadVectorEnv, make_vector_env  # noqa: E402
from mjquad.io import scenario  # noqa: E402
from mjquad.io.scenario import ScenarioError  # noqa: E402
from mjquad.resources import scenario_dir  # noqa: E402


def _no_warnings(fn, *args, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(*args, **kwargs)
    return [str(w.message) for w in caught]


# ------------------------------------------------------------------------------ gymnasium

@pytest.mark.parametrize("action", ["rpm", pytest.param("thrust_rates", marks=pytest.mark.slow),
                                    pytest.param("u", marks=pytest.mark.slow)])
def test_check_env_passes_without_a_warning(action):
    env = gym.make("mjquad/Hover-v0", action=action, duration_s=0.3)
    assert _no_warnings(check_env, env.unwrapped, skip_render_check=True) == []


@pytest.mark.slow
def test_check_env_passes_for_a_team_in_physical_units():
    env = MjquadEnv("free", action="u", duration_s=0.2, normalize_actions=False)
    warned = _no_warnings(check_env, env, skip_render_check=True)
    # the only remark allowed is Gymnasium's advice to normalise a physical action box
    assert all("symmetric and normalized" in w for w in warned), warned
    assert env.observation_space.shape == (3 * OWN_DIM,)
    assert env.action_space.shape == (12,)


def test_every_builtin_scenario_has_an_id_and_any_file_makes_one(tmp_path):
    names = sorted(p.stem for p in scenario_dir().glob("*.toml"))
    for name in names:
        assert f"mjquad/{name.capitalize()}-v0" in envs.GYM_IDS
    assert "mjquad/Hover-v0" in gym.registry
    raw = tomllib.loads((scenario_dir() / "hover.toml").read_text())
    path = tmp_path / "high_hover.toml"
    path.write_text((scenario_dir() / "hover.toml").read_text().replace(
        "altitude_m = 5.0", "altitude_m = 7.5"))
    assert raw["mission"]["altitude_m"] == 5.0
    env = gym.make("mjquad/Scenario-v0", scenario=str(path), start="air", duration_s=0.1)
    obs, _ = env.reset(seed=0)
    assert obs[2] == pytest.approx(7.5, abs=1e-12)  # measured z: the file's altitude
    env = gym.make("mjquad/Obstacle-v0", duration_s=0.1)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3 * OWN_DIM,)


def test_unknown_scenario_and_bad_options_fail_in_one_line():
    with pytest.raises(ScenarioError) as err:
        MjquadEnv("nowhere")
    assert "nowhere" in str(err.value) and "\n" not in str(err.value)
    for kwargs, needle in (({"action": "torque"}, "action = 'torque'"),
                           ({"reward": "race"}, "reward = 'race'"),
                           ({"start": "moon"}, "start = 'moon'"),
                           ({"duration_s": 0.0}, "duration_s = 0.0"),
                           ({"render_mode": "human"}, "render_mode = 'human'")):
        with pytest.raises(ValueError, match=needle):
            MjquadEnv("hover", **kwargs)
    env = MjquadEnv("hover", duration_s=0.1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(1, 4\) or \(4,\), got \(5,\)"):
        env.world.step(np.zeros(5))


def test_reset_seed_is_deterministic_bit_for_bit_and_seeds_differ():
    """Noise scenario: same seed -> identical observations and rewards; another seed differs
    by the sensor noise (sigma = 5 cm on z)."""
    def roll(env, seed):
        obs, _ = env.reset(seed=seed)
        rows, rewards = [obs], []
        for _ in range(30):
            obs, r, *_ = env.step(np.full(4, 0.1))
            rows.append(obs)
            rewards.append(r)
        return np.array(rows), np.array(rewards)

    env = MjquadEnv("noise", start="air", duration_s=1.0)
    a1, r1 = roll(env, 5)
    a2, r2 = roll(env, 5)
    b, _ = roll(env, 6)
    assert np.array_equal(a1, a2) and np.array_equal(r1, r2)
    a3, _ = roll(MjquadEnv("noise", start="air", duration_s=1.0), 5)  # a fresh build, too
    assert np.array_equal(a1, a3)
    dz = a1[:, 2] - b[:, 2]
    # The controllers (and the agent) see the estimator's output: the two seeds' altimeter
    # noises (sigma 5 cm each) reach it filtered, so the estimates differ, by less than the raw
    # readings' difference (std sqrt(2) x 5 cm = 7.1 cm) would.
    assert 0.0 < np.std(dz) < np.sqrt(2) * 0.05


def test_unseeded_env_starts_from_the_scenario_seed_and_then_draws_new_ones():
    env = MjquadEnv("noise", start="air", duration_s=0.1)
    env.reset()
    assert env.episode_seed == 0  # noise.toml's seed
    env.reset()
    second = env.episode_seed
    env.reset(seed=0)
    env.reset()
    assert env.episode_seed == second != 0


def test_the_observation_is_what_the_controller_measures():
    """reset(seed=s) on the noise scenario observes the same noisy altitude that
    `mjquad simulate --seed s` feeds its controller at t = 0."""
    sc = dataclasses.replace(scenario.load("noise"), duration_s=0.05)
    res = sim.run(sc, seed=3)  # the scenario's PID flight
    env = MjquadEnv("noise")
    obs, _ = env.reset(seed=3)
    assert split(obs)["p_W"][2] == res.trajectory.z_meas_m[0, 0]
    assert abs(obs[2] - res.trajectory.p_W[0, 0, 2]) > 1e-6  # the noise is there


# ------------------------------------------------------------------------------ vector

@pytest.mark.slow
def test_threads_step_the_same_worlds_as_a_sync_vector_env():
    kwargs = {"start": "air", "duration_s": 0.15, "action": "thrust_rates"}
    fns = [lambda i=i: MjquadEnv("noise", seed=10 + i, **kwargs) for i in range(3)]
    threaded = ThreadVectorEnv(fns, threads=3)
    plain = gym.vector.SyncVectorEnv([lambda i=i: MjquadEnv("noise", seed=10 + i, **kwargs)
                                      for i in range(3)])
    o1, _ = threaded.reset(seed=4)
    o2, _ = plain.reset(seed=4)
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(40):
        a = rng.uniform(-0.2, 0.2, (3, 4))
        s1, s2 = threaded.step(a), plain.step(a)
        for x, y in zip(s1[:4], s2[:4], strict=True):
            assert np.array_equal(x, y)
        resets += int(s1[3].sum())
    assert resets == 6  # 15 steps per episode: truncated at steps 15 and 31, in all three
    threaded.close()
    plain.close()


def test_make_vec_uses_the_threaded_form_with_distinct_worlds():
    vec = gym.make_vec("mjquad/Noise-v0", num_envs=2, start="air", duration_s=0.1)
    assert isinstance(vec.unwrapped, ThreadVectorEnv)
    vec.reset()
    obs, *_ = vec.step(np.zeros((2, 4)))
    assert obs[0, 2] != obs[1, 2]  # seeds scenario + 0 and + 1: different altitude noise
    vec.close()
    with pytest.raises(ValueError, match="num_envs = 0"):
        make_vector_env(0)


# ------------------------------------------------------------------------------ dm_env

class DmEnvRpmTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's own contract on the rotor-speed mode; 15 steps reach the time limit."""

    def make_object_under_test(self):
        return make_dm_env("hover", action="rpm", duration_s=0.1)

    def make_action_sequence(self):
        for _ in range(15):
            yield np.full((1, 4), 2000.0)


@pytest.mark.slow
class DmEnvTeamRatesTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """The same contract for a team in the thrust + body-rate mode."""

    def make_object_under_test(self):
        return make_dm_env("free", action="thrust_rates", start="air", duration_s=0.05)

    def make_action_sequence(self):
        for _ in range(8):
            yield np.tile([6.38, 0.0, 0.0, 0.1], (3, 1))


def test_dm_env_episode_ends_with_the_right_discount():
    env = make_dm_env("hover", action="u", start="air", duration_s=2.0)
    ts = env.reset()
    assert set(ts.observation) == {"p_W", "v_W", "rpy_rad", "w_B", "rotor_speed_rpm",
                                   "target_offset_W", "target_v_W", "yaw_error_rad"}
    while not ts.last():  # motors off: the drone falls 5 m and crashes
        ts = env.step(np.zeros((1, 4)))
    assert ts.discount == 0.0 and ts.reward == -10.0
    assert env.world.status == "crashed"
    env = make_dm_env("hover", action="rpm", duration_s=0.03)
    ts = env.reset()
    while not ts.last():
        ts = env.step(np.zeros((1, 4)))
    assert ts.discount == 1.0 and env.world.status == "completed"


# ------------------------------------------------------------------------------ rendering

def test_render_without_a_backend_is_one_clear_line(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "disable")
    with pytest.raises(RenderError) as err:
        MjquadEnv("hover", render_mode="rgb_array")
    text = str(err.value)
    assert "MUJOCO_GL=disable" in text and "\n" not in text


_RENDER_SCRIPT = textwrap.dedent("""
    import numpy as np, gymnasium as gym
    from gymnasium.utils.env_checker import check_env
    from mjquad.envs import render
    try:
        render.gl_context_class()
    except render.RenderError as e:
        print("NOGL", e)
        raise SystemExit(0)
    env = gym.make("mjquad/Hover-v0", render_mode="rgb_array", start="air", duration_s=0.2)
    check_env(env.unwrapped)
    env.reset(seed=0)
    f = env.render()
    blue = (f[..., 2].astype(int) - f[..., 0].astype(int)) > 50
    print("FRAME", f.shape[0], f.shape[1], f.dtype, int(blue.sum()),
          int(blue[180:300, 240:400].sum()))
""")


@pytest.mark.slow
def test_rgb_array_frames_show_the_drone_where_egl_works():
    """Rendering runs in a child process with MUJOCO_GL=egl (this process has GL disabled)."""
    env = {**os.environ, "MUJOCO_GL": "egl"}
    out = subprocess.run([sys.executable, "-c", _RENDER_SCRIPT], env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    line = next(x for x in out.stdout.splitlines() if x.startswith(("NOGL", "FRAME")))
    if line.startswith("NOGL"):
        pytest.skip(f"EGL does not work on this machine: {line[5:]}")
    _, h, w, dtype, blue, centre = line.split()
    assert (int(h), int(w), dtype) == (480, 640, "uint8")
    # the drone's blue hull fills a few thousand pixels, nearly all around the image centre
    assert int(blue) > 500 and int(centre) >= 0.9 * int(blue)


# ------------------------------------------------------------------------------ recording

def test_a_recorded_episode_is_a_result_with_metrics():
    env = MjquadEnv("hover", action="u", start="air", duration_s=0.5, record=True,
                    normalize_actions=False)
    env.reset(seed=0)
    p = env.world.params
    for _ in range(50):
        env.step(np.array([p.mass_kg * p.gravity_mps2, 0.0, 0.0, 0.0]))
    res = env.world.result()
    assert res.trajectory.p_W.shape == (50, 1, 3)
    assert res.status == "completed" and res.metrics["drones"][0]["max_deviation_m"] < 1e-3
    with pytest.raises(RuntimeError, match="record=True"):
        MjquadEnv("hover", duration_s=0.1).world.result()
