"""The Python API refuses bad arguments where they are given, with a message naming the
argument and its value: a Scenario changed in code, seeds, an episode's start, and the
learning environments' actions (NaN actions are refused, not flown)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mjquad import sim
from mjquad.io import scenario, scenario_check
from mjquad.io.scenario import ScenarioError
from mjquad.io.schema import dump


@pytest.fixture(scope="module")
def hover():
    return dataclasses.replace(scenario.load("hover"), duration_s=0.2)


def _in(section: str, **kw):
    def change(sc):
        return dataclasses.replace(sc, **{section: dataclasses.replace(getattr(sc, section),
                                                                       **kw)})
    return change


@pytest.mark.parametrize(("change", "message"), [
    (lambda sc: dataclasses.replace(sc, duration_s=float("nan")),
     "duration_s = nan: must be a number > 0"),  # (this one used to hang: it never ended)
    (lambda sc: dataclasses.replace(sc, duration_s=-1.0), "duration_s = -1.0: must be"),
    (_in("mission", altitude_m=float("nan")), "mission.altitude_m = nan: must be a number > 0"),
    (_in("wind", kind="hurricane"), "wind.kind = 'hurricane': must be one of"),
    (_in("team", leader=7), "team.leader = 7: must be < team.size = 1"),
    (_in("team", size=2.5), "team.size = 2.5: must be an integer >= 1"),
    (_in("mission", start_m=(1.0, 2.0, 3.0)), "mission.start_m = [1.0, 2.0, 3.0]: must be"),
    (_in("sensors", gyro_bias_radps=(0.1, 0.2)), "sensors.gyro_bias_radps = [0.1, 0.2]"),
])
def test_a_scenario_changed_in_code_is_checked_at_build(change, message, hover):
    with pytest.raises(ScenarioError, match=r"^scenario 'hover' \(.*hover\.toml\): ") as e:
        sim.build(change(hover))
    assert message in str(e.value)


def test_every_built_in_scenario_passes_its_own_check():
    from mjquad.resources import scenario_dir

    for path in scenario_dir().glob("*.toml"):
        sc = scenario.load(path)
        assert scenario_check.check(sc) is sc
        assert scenario.from_dict(dump(sc), source=sc.source,
                                  default_name=sc.name) == sc  # dump is load's inverse


def test_a_scenario_name_instead_of_a_scenario_is_a_type_error():
    with pytest.raises(TypeError, match="expected a Scenario .* got str 'hover'"):
        sim.run("hover")


@pytest.mark.parametrize("seed", [-1, 2**32, 1.5, "3", True, None])
def test_bad_seeds_are_refused_by_run_reseed_and_episodes(seed, hover):
    """A build seeds composer's 32-bit RandomState: 0 .. 2**32 - 1. An episode's seed only
    seeds its numpy Generator: any integer >= 0 (a vector env seeds s, s + 1, ...)."""
    built = sim.build(hover)
    if seed is not None:
        with pytest.raises(ValueError, match=r"seed = .*: must be an integer in 0 \.\. "):
            sim.build(hover, seed=seed)
    if seed == 2**32:
        assert sim.reseed(built, seed).episode.seed == 2**32
        return
    with pytest.raises(ValueError, match=r"seed = .*: must be an integer >= 0"):
        sim.reseed(built, seed)
    with pytest.raises(ValueError, match=r"seed = .*: must be an integer >= 0"):
        built.task.set_episode(episode=dataclasses.replace(built.episode, seed=seed))
    assert sim.reseed(built, np.int64(7)).episode.seed == 7


def test_environment_seeds_are_checked_before_any_reset():
    pytest.importorskip("gymnasium", reason="the rl extra (gymnasium) is not installed")
    from mjquad.envs.gym_env import MjquadEnv

    env = MjquadEnv("hover", duration_s=0.1)
    for bad in (-1, 1.5, "0"):
        with pytest.raises(ValueError, match=r"seed = .*: must be an integer >= 0"):
            env.reset(seed=bad)
    with pytest.raises(ValueError, match=r"seed = 1.5: must be an integer >= 0"):
        MjquadEnv("hover", duration_s=0.1, seed=1.5)
    assert env.reset(seed=2**32)[1]["seed"] == 2**32


@pytest.mark.parametrize(("change", "message"), [
    (dict(initial_rotor_rpm=-500.0), "initial_rotor_rpm = -500.0: must be a finite number >= 0"),
    (dict(initial_rotor_rpm=float("nan")), "initial_rotor_rpm = nan"),
    (dict(failures=((0, float("nan")),)), "failure of drone 0 at nan s: must be >= 0"),
])
def test_an_episode_start_is_checked_when_set(change, message, hover):
    built = sim.build(hover)
    with pytest.raises(ValueError) as e:
        built.task.set_episode(episode=dataclasses.replace(built.episode, **change))
    assert message in str(e.value)


@pytest.mark.parametrize(("field", "value", "message"), [
    ("p_W", [[0.0, 0.0, 1.0]], "initial_state.p_W must be a numpy array of shape (1, 3)"),
    ("p_W", np.array([[0.0, np.nan, 1.0]]), "initial_state.p_W must be finite numbers"),
    ("q_WB", np.zeros((1, 4)), "initial_state.q_WB of drone(s) [0] is zero: not a rotation"),
])
def test_an_initial_state_is_checked_when_set(field, value, message, hover):
    built = sim.build(hover)
    state = dataclasses.replace(built.episode.initial_state, **{field: value})
    with pytest.raises(ValueError) as e:
        built.task.set_episode(episode=dataclasses.replace(built.episode, initial_state=state))
    assert message in str(e.value)


def test_environment_actions_must_be_finite_real_and_of_the_right_shape():
    from mjquad.envs.world import World

    w = World(scenario.load("hover"), action="rpm", duration_s=0.1)
    w.reset(0)
    for bad, message in [(np.full(4, np.nan), r"action must be finite numbers: not at "),
                         (np.zeros(3), r"action must have shape \(1, 4\) or \(4,\), got \(3,\)"),
                         (np.zeros((2, 2)), r"got \(2, 2\)"),
                         (np.full(4, 1j), "action must be real numbers"),
                         ("abcd", "action must be real numbers")]:
        with pytest.raises(ValueError, match=message):
            w.step(bad)
    assert w.step(np.full(4, 3000.0)).obs.shape[0] == 1  # still flies after refusals


def test_pettingzoo_refuses_unknown_agents_and_a_list_of_actions():
    pytest.importorskip("pettingzoo", reason="the rl extra (pettingzoo) is not installed")
    from mjquad.envs.pz_env import parallel_env

    env = parallel_env("free")
    env.reset(seed=0)
    ok = {a: np.zeros(4) for a in env.agents}
    with pytest.raises(ValueError, match=r"actions for unknown agent\(s\) \['drone7'\]"):
        env.step({**ok, "drone7": np.zeros(4)})
    with pytest.raises(ValueError, match="actions must be a dict"):
        env.step(list(ok.values()))
    with pytest.raises(ValueError, match=r"action of 'drone_1' must be finite|action of"):
        env.step({**ok, env.agents[1]: np.full(4, np.nan)})


@pytest.mark.parametrize(("controller", "change", "message"), [
    ("pid", dict(K=(float("nan"), -1.0, -1.0)), "pid K must be finite numbers, got (nan"),
    ("pid", dict(z_ki=float("nan")), "pid z_ki must be finite numbers, got nan"),
    ("pid", dict(z_kp=float("inf")), "pid z_kp must be finite numbers, got inf"),
    ("pid", dict(z_kp="1"), "pid z_kp must be finite numbers, got '1'"),
    ("backstepping", dict(k1=(float("nan"), 1.0, 1.0)), "backstepping k1 must be finite"),
])
def test_gains_refuse_nan_inf_and_text(controller, change, message):
    """NaN passes every range check (its comparisons are all false): refused first."""
    from mjquad.io import gains

    with pytest.raises(ValueError) as e:
        dataclasses.replace(gains.load(controller, "default"), **change)
    assert message in str(e.value)


@pytest.mark.parametrize("bad", ["default", [], None])
def test_a_controller_needs_gain_objects(bad):
    from mjquad.control.pid import PIDController

    params = sim.vehicle_probe(0.005, "Euler").params
    with pytest.raises(TypeError, match="gains must be"):
        PIDController(params, bad)


@pytest.mark.parametrize(("make", "message"), [
    (lambda w: w.ConstantWind(5.0, (0.0, 0.0, 0.0)), "wind direction = (0.0, 0.0, 0.0): must"),
    (lambda w: w.ConstantWind(float("nan"), (1.0, 0.0, 0.0)), "wind speed_mps = nan: must"),
    (lambda w: w.ConstantWind(-1.0, (1.0, 0.0, 0.0)), "wind speed_mps = -1.0: must"),
    (lambda w: w.ConstantWind(5.0, (1.0, 0.0)), "wind direction = (1.0, 0.0): must be 3"),
    (lambda w: w.GustWind(5.0, (1.0, 0.0, 0.0), period_s=float("inf"), duration_s=1.0),
     "gust period_s = inf: must be a finite number > 0"),
])
def test_wind_fields_refuse_what_would_fly_nan(make, message):
    from mjquad.physics import wind

    with pytest.raises(ValueError) as e:
        make(wind)
    assert message in str(e.value)


@pytest.mark.parametrize(("change", "message"), [
    (dict(control_dt_s=0.0), "sensor control_dt_s = 0.0: must be a finite number > 0"),
    (dict(altitude_noise_std_m=float("inf")), "sensor altitude_noise_std_m = inf"),
    (dict(gyro_bias_radps=(0.1, 0.2)), "sensor gyro_bias_radps = (0.1, 0.2): must be 3"),
    (dict(gnss_period_steps=1.5), "sensor gnss_period_steps = 1.5: must be an integer >= 1"),
])
def test_the_sensor_suite_checks_its_arguments(change, message):
    from mjquad.physics.sensors import SensorSuite

    with pytest.raises(ValueError) as e:
        SensorSuite(**{"control_dt_s": 0.01, "altitude_noise_std_m": 0.05, **change},
                    gravity_W=(0.0, 0.0, -9.81))
    assert message in str(e.value)


def test_assignment_needs_as_many_slots_as_drones():
    from mjquad.team import formation

    with pytest.raises(ValueError, match="1 slots for 2 drones"):
        formation.assign(np.zeros((2, 3)), np.zeros((1, 3)))
    with pytest.raises(formation.FormationError, match=r"spacing_m must be a finite number"):
        formation.slots("line", 3, float("inf"))
    with pytest.raises(formation.FormationError, match=r"needs 2 finite \(x, y, z\) offsets"):
        formation.slots("custom", 2, 10.0, np.zeros((2, 2)))


@pytest.mark.parametrize(("kwargs", "message"), [
    (dict(duration_s=float("inf")), "duration_s = inf: must be a finite number > 0"),
    (dict(duration_s=1e7), "duration_s = 10000000.0: must be <= 86400 s"),
    (dict(duration_s=True), "duration_s = True: must be a finite number > 0"),
    (dict(record="yes"), "record = 'yes': must be True or False"),
    (dict(rate_bandwidth_radps=float("inf"), action="thrust_rates"),
     "rate bandwidth_radps = inf"),
    (dict(max_rate_radps=(float("inf"), 1.0, 1.0), action="thrust_rates"),
     "max_rate_radps = (inf, 1.0, 1.0): must be 3 finite numbers"),
])
def test_environment_options_are_checked(kwargs, message):
    from mjquad.envs.world import World

    with pytest.raises((ValueError, TypeError)) as e:
        World("hover", **kwargs)
    assert message in str(e.value)


def test_numpy_values_are_as_good_as_python_ones(hover):
    """What the checks must not refuse: numpy numbers and arrays where numbers are meant."""
    from mjquad.io import gains

    g = dataclasses.replace(gains.load("pid", "default"), K=np.array([-1.0, -1.0, -1.0]))
    assert np.all(np.asarray(g.K) < 0)
    built = sim.build(hover)
    for rpm in (np.float32(3000.0), np.int64(3000)):
        built.task.set_episode(episode=dataclasses.replace(built.episode, initial_rotor_rpm=rpm))


@pytest.mark.parametrize(("kwargs", "message"), [
    (dict(gains=5), "gains must be a preset name or a TOML path, got int 5"),
    (dict(stream="yes"), "stream must be a StreamConfig or None, got str 'yes'"),
])
def test_run_arguments_of_the_wrong_type(kwargs, message, hover):
    with pytest.raises(TypeError, match=message):
        sim.run(hover, **kwargs)


def test_gymnasium_ids_and_vector_options():
    gym = pytest.importorskip("gymnasium", reason="the rl extra (gymnasium) is not installed")
    import mjquad.envs  # noqa: F401  (registers the ids)
    from mjquad.envs.gym_env import MjquadEnv
    from mjquad.envs.vector import ThreadVectorEnv

    with pytest.raises(TypeError, match="mjquad/Scenario-v0 needs scenario="):
        gym.make("mjquad/Scenario-v0")
    with pytest.raises(ValueError, match="threads = 0: must be an integer >= 1"):
        ThreadVectorEnv([lambda: MjquadEnv("hover", duration_s=0.1)] * 2, threads=0)
    env = MjquadEnv("hover", duration_s=0.1, render_size=np.array([64, 48]))
    assert env.render_size == (64, 48)


def test_dm_env_names_a_bad_action():
    from mjquad.envs import make_dm_env

    env = make_dm_env("hover", duration_s=0.1)
    env.reset()
    with pytest.raises(ValueError, match="action must be real numbers"):
        env.step("abcd")


def test_turbulence_refuses_a_height_below_the_floor():
    from mjquad.physics.turbulence import DrydenTurbulence

    with pytest.raises(ValueError, match=r"turbulence height_m = -10: must be a finite number"):
        DrydenTurbulence(5.0, (1.0, 0.0, 0.0), height_m=-10)


def test_a_transition_plan_names_mismatched_offsets_and_a_nan_guard():
    from mjquad.team import formation

    start = formation.slots("line", 3, 5.0)
    with pytest.raises(ValueError, match=r"both \(m, 3\) and finite: got \(3, 3\) and \(2, 3\)"):
        formation.plan_transition(start, formation.slots("line", 2, 5.0), 2.0)
    with pytest.raises(ValueError, match="plan_transition guard_m = nan: must be a number >= 0"):
        formation.plan_transition(start, formation.slots("column", 3, 5.0), float("nan"))


def test_what_the_checks_must_keep_accepting(hover, tmp_path):
    """Found by review: a scenario whose control rate is changed in code keeps the default
    recording rate as if unset (a file would), a gain file may be a Path, and a stream such
    as /dev/stdout is a valid output."""
    from pathlib import Path

    from mjquad.io.outputs import check_writable

    slow = dataclasses.replace(hover, physics=dataclasses.replace(hover.physics,
                                                                  control_timestep_s=0.05))
    assert scenario_check.check(slow) is slow
    preset = Path(__file__).parents[1] / "gains" / "pid_default.toml"
    path_gains = dataclasses.replace(hover, controller=dataclasses.replace(
        hover.controller, gains=preset))
    assert sim.run(path_gains).status == "completed"
    check_writable(Path("/dev/stdout"), "--metrics")
    check_writable(tmp_path / "new" / "m.json", "--metrics")
    assert [p.name for p in (tmp_path / "new").iterdir()] == []  # (the probe is removed)


def test_a_program_may_fly_what_a_file_may_not():
    """The loader's safety rules are a file's: a team set 1.5 m apart in code builds (to see
    what happens), while each value is still checked."""
    sc = scenario.load("free")
    close = dataclasses.replace(sc, duration_s=0.2, team=dataclasses.replace(
        sc.team, size=3, formation="custom",
        offsets_m=((0.0, 0.0, 0.0), (0.0, 1.5, 0.0), (0.0, 20.0, 0.0))))
    assert scenario_check.check(close) is close
    assert sim.run(close).status in ("completed", "collision")
