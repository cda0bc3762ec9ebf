"""Action-mode and reward oracles of the learning environments: each number comes from the
physics (ground effect, rotor lag, the rate loop's design), not from a previous run."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from mjquad.envs.actions import ActionController, RateLoop, make_mode, moment_limits_nm
from mjquad.envs.world import World
from mjquad.io import scenario
from mjquad.physics import thrust
from mjquad.physics.aero import GroundEffect
from mjquad.physics.mixer import Mixer
from mjquad.resources import scenario_dir


def _hover_u(params) -> np.ndarray:
    return np.array([[params.mass_kg * params.gravity_mps2, 0.0, 0.0, 0.0]])


@pytest.mark.parametrize("mode", ["u", "rpm"])
def test_weight_balancing_thrust_holds_altitude_up_to_the_ground_effect(mode):
    """In the air at 5 m with U1 = m g and zero moments (or each rotor at the speed whose
    thrust is m g / 4), the only net force is the ground effect's extra lift,
    a = g (1 / (1 - (R / 4h)^2) - 1) at rotor height h. Semi-implicit Euler integrates a
    constant a to z_n = a dt^2 n (n + 1) / 2 after n physics steps; nothing else may move."""
    w = World("hover", action=mode, start="air", duration_s=3.0)
    w.reset(0)
    p = w.params
    mg = p.mass_kg * p.gravity_mps2
    if mode == "u":
        action = _hover_u(p)
        cmd = Mixer(p).speeds_from_u(action)  # what the task's mixer commands
    else:
        cmd = action = np.full((1, 4), thrust.invert(p.thrust_poly, mg / 4))
    z0 = w.state().p_W[0, 2]
    ratio = GroundEffect(p).ratio(w.task.view.rotor_height(w.env.physics))
    a = float((thrust.evaluate(p.thrust_poly, cmd) * ratio).sum()) / p.mass_kg - p.gravity_mps2
    steps = 200
    for _ in range(steps):
        out = w.step(action)
    n = steps * round(w.control_dt_s / w.env.physics.model.opt.timestep)
    dt = w.env.physics.model.opt.timestep
    expected = 0.5 * a * dt * dt * n * (n + 1)
    s = w.state()
    assert 5e-4 < expected < 2e-3  # the ground effect at 5 m is small but not nothing
    assert s.p_W[0, 2] - z0 == pytest.approx(expected, rel=5e-3)
    assert np.abs(s.p_W[0, :2]).max() < 1e-12 and np.abs(s.w_B).max() < 1e-12
    assert out.status == "running" and out.terms["alive"][0] == 1.0


def test_rotor_speeds_follow_the_command_with_the_motor_lag():
    """Rotor mode on the floor (1000 RPM lifts nothing): the observed speed after k control
    steps is w_c (1 - exp(-k T / tau)), the exactly discretised first-order lag."""
    w = World("hover", action="rpm", duration_s=1.0)
    w.reset(0)
    tau = w.params.motor_time_constant_s
    for k in range(1, 41):
        out = w.step(np.full(4, 1000.0))
        want = 1000.0 * (1.0 - np.exp(-k * w.control_dt_s / tau))
        np.testing.assert_allclose(out.obs[0, 12:16], want, rtol=1e-12)
    assert w.state().p_W[0, 2] < 0.06  # still standing
    out = w.step(np.full(4, 1e6))  # commands beyond the range are clipped to it
    assert w.task.rotors.cmd_rpm.max() == w.params.speed_range_rpm[1]


@pytest.mark.parametrize("axis, rate", [(2, 1.0), (0, 0.5), (1, -0.5)])
def test_body_rate_command_is_reached_as_designed(axis, rate):
    """thrust_rates: a rate step is reached with the design's second-order response
    (bandwidth 10 rad/s, damping 0.7): overshoot <= 10 % (4.6 % for the linear design) and,
    after 1 s, within 1 % (the linear envelope exp(-7) / sqrt(1 - 0.49) = 0.13 %, plus the
    linearisation of thrust and lag about hover). The other axes stay still."""
    w = World("hover", action="thrust_rates", start="air", duration_s=2.0)
    w.reset(0)
    cmd = np.zeros(3)
    cmd[axis] = rate
    a = np.array([[w.params.mass_kg * w.params.gravity_mps2, *cmd]])
    peak = 0.0
    for _ in range(100):
        w.step(a)
        wb = w.state().w_B[0]
        peak = max(peak, wb[axis] / rate)
        others = np.delete(wb, axis)
        # only the rotors' gyroscopic and reaction torques couple the axes, and their loops
        # hold them: below 0.1 % of the command
        assert np.abs(others).max() < 1e-3 * abs(rate)
    assert 1.0 < peak <= 1.10
    assert w.state().w_B[0, axis] == pytest.approx(rate, rel=1e-2)


def test_rate_loop_gains_come_from_the_vehicle():
    w = World("hover", action="thrust_rates", duration_s=0.1)
    loop = RateLoop(w.params, bandwidth_radps=10.0, damping=0.7)
    tau = w.params.motor_time_constant_s
    assert loop.a_per_s == pytest.approx(tau * 100.0)
    assert loop.beta[:2] == pytest.approx([0.0, 0.0], abs=1e-12)  # vertical rotor axes
    assert 1.0 < loop.beta[2] < 1.5  # the OS4's yaw reaction torque
    # the characteristic polynomial tau s^2 + (1 + c + a beta tau) s + a has the design poles
    for k in range(3):
        poles = np.roots([tau, 1 + loop.c[k] + loop.a_per_s * loop.beta[k] * tau, loop.a_per_s])
        assert np.abs(poles) == pytest.approx([10.0, 10.0])
        assert -poles.real / np.abs(poles) == pytest.approx([0.7, 0.7])
    with pytest.raises(ValueError, match="bandwidth_radps"):
        RateLoop(w.params, bandwidth_radps=0.0)
    with pytest.raises(ValueError, match="mode = 'pid'"):
        ActionController("pid", w.params)


def test_action_boxes_are_the_vehicle_limits():
    w = World("hover", duration_s=0.1)
    p = w.params
    mixer = Mixer(p)
    u = make_mode("u", p)
    assert u.low[0] == 4 * mixer.t_min and u.high[0] == 4 * mixer.t_max
    m = moment_limits_nm(mixer, p)
    for k in range(3):  # the box's corner moment at hover thrust just fits the rotor range
        cmd = _hover_u(p).copy()
        cmd[0, k + 1] = m[k]
        t = cmd @ mixer.inverse.T
        assert t.min() >= mixer.t_min - 1e-9 and t.max() <= mixer.t_max + 1e-9
        assert min(t.min() - mixer.t_min, mixer.t_max - t.max()) < 1e-9
    rpm = make_mode("rpm", p)
    assert list(rpm.low) == [0.0] * 4 and list(rpm.high) == [p.speed_range_rpm[1]] * 4
    x = np.array([1000.0, 2000.0, 3000.0, 6850.0])
    assert rpm.to_physical(rpm.to_normalized(x)) == pytest.approx(x)
    with pytest.raises(ValueError, match="max_rate_radps"):
        make_mode("thrust_rates", p, max_rate_radps=(1.0, 0.0, 1.0))


# ------------------------------------------------------------------------------ rewards

def test_hover_reward_terms_from_the_ground_start():
    """On the floor, the reference is 5 m up: position = -(5 - z0) / 10 m; terms sum."""
    w = World("hover", action="rpm", duration_s=0.5)
    w.reset(0)
    z0 = w.state().p_W[0, 2]
    out = w.step(np.zeros(4))
    assert out.terms["position"][0] == pytest.approx(-(5.0 - z0) / 10.0, abs=1e-3)
    assert out.terms["alive"][0] == 1.0 and out.terms["crash"][0] == 0.0
    assert out.reward[0] == pytest.approx(sum(v[0] for v in out.terms.values()), abs=1e-15)
    assert set(out.terms) == {"alive", "position", "attitude", "rate", "crash"}


def test_falling_without_thrust_crashes_with_the_crash_term():
    """Motors off at 5 m: the drone hits the floor (well above the 2 m/s crash speed) about
    1 s later (free fall: 1.01 s, longer with the rotors spinning down)."""
    w = World("hover", action="u", start="air", duration_s=3.0)
    w.reset(0)
    for _ in range(300):
        out = w.step(np.zeros(4))
        if out.terminated or out.truncated:
            break
    assert out.terminated and out.status == "crashed"
    assert 1.0 <= w.steps * w.control_dt_s <= 1.5
    assert out.terms["crash"][0] == -10.0 and out.terms["alive"][0] == 0.0
    assert out.reward[0] == -10.0
    with pytest.raises(RuntimeError, match="call reset"):
        w.step(np.zeros(4))


def test_formation_terms_measure_the_ideal_slots():
    """The wedge starts in its slots on the floor; the ideal slots are at the mission
    altitude (10 m): each follower's formation term is -0.5 (10 - z0) / 10; in the air it is
    0. The leader has no formation term."""
    w = World("free", action="rpm", duration_s=0.2)
    w.reset(0)
    z0 = w.state().p_W[:, 2]
    out = w.step(np.zeros(12))
    f = out.terms["formation"]
    assert f[0] == 0.0
    assert f[1:] == pytest.approx(-0.5 * (10.0 - z0[1:]) / 10.0, abs=1e-3)
    w = World("free", action="u", start="air", duration_s=0.2)
    w.reset(0)
    out = w.step(np.tile(_hover_u(w.params), (3, 1)))
    assert np.abs(out.terms["formation"]).max() < 1e-6
    assert np.abs(out.terms["separation"]).max() == 0.0


def test_separation_term_flags_drones_too_close():
    # The loader (and a build) refuses slots closer than it can fly safely, so the too-close
    # team is a valid one whose drone 1 is then moved 1.5 m from drone 0 (a state the
    # reward must still score).
    raw = tomllib.loads((scenario_dir() / "free.toml").read_text())
    raw["team"] = {"size": 3, "formation": "custom", "offsets_m": [[0, 0], [0, 5], [0, 20]]}
    raw["safety"]["min_separation_m"] = 2.0
    sc = scenario.from_dict(raw, source="close.toml")
    w = World(sc, action="u", start="air", duration_s=0.1)
    w.reset(0)
    physics = w.env.physics
    state = w.task.view.state(physics)
    p_W = state.p_W.copy()
    p_W[1] = p_W[0] + (p_W[1] - p_W[0]) * 1.5 / np.linalg.norm(p_W[1] - p_W[0])
    w.task.view.set_state(physics, dataclasses.replace(state, p_W=p_W))
    physics.forward()
    out = w.step(np.tile(_hover_u(w.params), (3, 1)))
    assert list(out.terms["separation"]) == [-1.0, -1.0, 0.0]


def test_the_adapters_attitude_law_levels_to_the_commanded_angles():
    """The ``Controller`` role's attitude law (angle error -> body rates -> rate loop) holds
    commanded angles under the task's full aerodynamics: within 1 mrad after 3 s (outer-loop
    time constant 4 zeta / omega = 0.28 s, so 10 time constants)."""
    from mjquad.physics.rotations import euler_zyx
    from tests.util import AttitudeOnly, air_state, make_env

    rpy_d = np.array([[0.1, -0.05, 0.2]])
    env, task = make_env(
        air_state([[0.0, 0.0, 5.0]]), dt=0.005, rotor_rpm="hover",
        effects=("ground_effect", "body_drag", "rotor_inertia"),
        controller=lambda p: AttitudeOnly(ActionController("thrust_rates", p), rpy_d))
    for _ in range(300):
        env.step(np.zeros(0))
    rpy = euler_zyx(task.view.state(env.physics).q_WB)
    np.testing.assert_allclose(rpy, rpy_d, atol=1e-3)


def test_a_state_outside_the_observation_box_ends_the_episode():
    """Starting 2500 m out (the box holds positions within 2000 m): the observation is clipped
    to the box and the first step terminates, naming the value."""
    raw = tomllib.loads((scenario_dir() / "hover.toml").read_text())
    raw["mission"]["start_m"] = [2500.0, 0.0]
    w = World(scenario.from_dict(raw, source="far.toml"), action="u", start="air",
              duration_s=1.0)
    obs = w.reset(0)
    assert obs[0, 0] == 2000.0
    out = w.step(_hover_u(w.params))
    assert out.terminated and out.status == "out_of_bounds"
    assert "drone 0: p_W[0] = 2500" in out.message
    assert out.terms["crash"][0] == -10.0
