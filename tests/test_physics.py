"""Physics oracles: hover, free fall, torque signs, motor lag, aerodynamics, transmissions."""

import mujoco
import numpy as np
import pytest

from mjquad.physics import thrust
from mjquad.physics.aero import AeroInput, BodyDrag, GroundEffect, RotorInertia
from mjquad.resources import os4_model_path
from tests.util import air_state, make_env

G = 9.81


def test_standalone_model_hovers_on_its_keyframe():
    model = mujoco.MjModel.from_xml_path(str(os4_model_path()))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("hover").id)
    # Keyframe ctrl is m g / 4 per rotor, m read from the model.
    mass = model.body("base").subtreemass[0]
    np.testing.assert_allclose(data.ctrl[:4], mass * G / 4, rtol=1e-6)
    for _ in range(2000):
        mujoco.mj_step(model, data)
    # Force balance is exact to the 7 digits of the keyframe: drift < 1/2 (1e-6 g) t^2.
    assert abs(data.qpos[2] - 1.0) < 0.5 * 1e-6 * G * (2000 * model.opt.timestep) ** 2
    assert np.all(data.warning.number == 0)


def test_hover_at_the_polynomial_hover_speed_holds_position():
    env, task = make_env(air_state([[0, 0, 10.0]]), rotor_rpm="hover")
    w_h = float(thrust.invert(task.params.thrust_poly, task.params.hover_thrust_n))
    for _ in range(200):  # 2 s
        env.step(np.full(4, w_h))
    p = task.view.state(env.physics).p_W[0]
    # Thrust error of the inversion is < 1e-12 N: drift bound 1/2 (4e-12/m) t^2, plus round-off.
    assert np.linalg.norm(p - [0, 0, 10.0]) < 1e-9
    assert np.all(env.physics.data.warning.number == 0)


@pytest.mark.parametrize("dt", [0.001, 0.002, 0.005])
def test_free_fall_matches_semi_implicit_euler(dt):
    env, task = make_env(air_state([[0, 0, 50.0]]), dt=dt, control_dt=10 * dt)
    steps = 0
    for _ in range(20):
        env.step(np.zeros(4))
        steps += 10
    z = task.view.state(env.physics).p_W[0, 2]
    t = steps * dt
    # Semi-implicit Euler: z_n = z0 - g dt^2 n (n + 1) / 2, i.e. 1/2 g t^2 + 1/2 g t dt.
    assert z == pytest.approx(50.0 - G * dt**2 * steps * (steps + 1) / 2, abs=1e-9)
    assert abs(z - (50.0 - 0.5 * G * t**2)) == pytest.approx(0.5 * G * t * dt, rel=1e-6)


@pytest.mark.parametrize("linear", [True, False])
@pytest.mark.parametrize("rotor", [0, 1, 2, 3])
def test_each_rotor_alone_gives_the_predicted_moments(rotor, linear):
    env, task = make_env(air_state([[0, 0, 10.0]]), linear=linear)
    physics = env.physics
    p = task.params
    T = 2.0
    rpm = np.zeros((1, 4))
    rpm[0, rotor] = float(thrust.invert(p.thrust_poly, T))
    task.rotors.reset(rpm)
    task.apply_rotor_forces(physics)
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
    alpha_B = physics.data.qacc[task.view.qvel_idx[0, 3:]]
    acc_W = physics.data.qacc[task.view.qvel_idx[0, :3]]
    x, y, _ = p.rotor_pos_B[rotor]
    spin = p.spin[rotor]
    Ixx, Iyy, Izz = p.inertia_kgm2
    # Rotor 1 front (+x), 2 left (+y), 3 back, 4 right; 1 and 3 spin counter-clockwise.
    assert spin == (1 if rotor in (0, 2) else -1)
    expected = np.array([y * T / Ixx, -x * T / Iyy, -spin * p.drag_ratio_m * T / Izz])
    np.testing.assert_allclose(alpha_B, expected, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(acc_W, [0, 0, T / p.mass_kg - G], rtol=1e-9, atol=1e-9)
    # Signs from the geometry: front rotor pitches nose up (-y moment), left rotor rolls right.
    assert np.sign(alpha_B[0]) == np.sign(y) or y == 0
    assert np.sign(alpha_B[2]) == -spin


def test_motor_lag_reaches_63_percent_at_the_time_constant():
    env, task = make_env(air_state([[0, 0, 10.0]]), dt=0.002, control_dt=0.002)
    tau = task.params.motor_time_constant_s
    n = round(tau / 0.002)
    assert n * 0.002 == pytest.approx(tau)  # 0.178 s = 89 steps
    cmd = 5000.0
    for _ in range(n):
        env.step(np.full(4, cmd))
    # Exact discretisation: w(tau) = cmd (1 - e^-1).
    np.testing.assert_allclose(task.rotors.speed_rpm, cmd * (1 - np.exp(-1.0)), rtol=1e-12)


def _params():
    env, task = make_env(air_state([[0, 0, 10.0]]))
    return task.params


def test_ground_effect_ratio_at_known_heights():
    p = _params()
    ge = GroundEffect(p)
    R = p.rotor_radius_m
    # Cheeseman-Bennett: 1 / (1 - (R / 4z)^2); at z = R: 16/15; at z = 2R: 64/63.
    assert ge.ratio(np.array(R)) == pytest.approx(16 / 15, rel=1e-12)
    assert ge.ratio(np.array(2 * R)) == pytest.approx(64 / 63, rel=1e-12)
    # Clamped below 0.6 R: constant 1 / (1 - (1 / 2.4)^2).
    assert ge.ratio(np.array(0.01)) == pytest.approx(1 / (1 - (1 / 2.4) ** 2), rel=1e-12)
    assert ge.ratio(np.array(100.0)) == pytest.approx(1.0, abs=1e-6)


def test_ground_effect_in_flight_lifts_more_near_the_floor():
    high, t_high = make_env(air_state([[0, 0, 10.0]]), effects=("ground_effect",))
    low, t_low = make_env(air_state([[0, 0, 0.2]]), effects=("ground_effect",))
    for env, task in ((high, t_high), (low, t_low)):
        task.rotors.reset(np.full((1, 4), 3000.0))
        task.apply_rotor_forces(env.physics)
    ge = GroundEffect(t_low.params)
    expected = (ge.ratio(t_low.view.rotor_height(low.physics)[0])
                / ge.ratio(t_high.view.rotor_height(high.physics)[0]))
    np.testing.assert_allclose(t_low.thrust_n[0] / t_high.thrust_n[0], expected, rtol=1e-9)


def test_body_drag_at_a_known_airspeed():
    p = _params()
    drag = BodyDrag(p, air_density_kgpm3=1.293)
    R = np.eye(3)[None]
    v = np.array([[10.0, 0.0, 0.0]])
    F = drag.force_B(R, v)
    # 1/2 rho (C A) v |v| = 0.5 * 1.293 * 0.0066 * 100 = 0.42669 N, opposing the motion.
    np.testing.assert_allclose(F, [[-0.5 * 1.293 * 0.0066 * 100.0, 0, 0]], rtol=1e-12)
    # Wind enters through the air-relative velocity: flying with the wind gives no drag.
    inp = AeroInput(R, v, np.zeros((1, 3)), np.ones((1, 4)), np.zeros((1, 4)),
                    np.zeros((1, 4)), v.copy())
    F_B, tau_B = np.zeros((1, 3)), np.zeros((1, 3))
    drag.add_wrench_B(inp, F_B, tau_B)
    np.testing.assert_allclose(F_B, 0.0, atol=1e-15)


def test_gyroscopic_torque_of_unbalanced_rotors():
    p = _params()
    gyro = RotorInertia(p)
    w_B = np.array([[1.0, 0.0, 0.0]])  # rolling at 1 rad/s
    speed = np.array([[3000.0, 2000.0, 3000.0, 2000.0]])  # rotors 1, 3 (ccw) faster
    inp = AeroInput(np.eye(3)[None], np.zeros((1, 3)), w_B, np.ones((1, 4)), speed,
                    np.zeros((1, 4)), None)
    F_B, tau_B = np.zeros((1, 3)), np.zeros((1, 3))
    gyro.add_wrench_B(inp, F_B, tau_B)
    h_z = p.rotor_inertia_kgm2 * (2 * 3000.0 - 2 * 2000.0) * 2 * np.pi / 60
    np.testing.assert_allclose(tau_B, -np.cross(w_B, [[0, 0, h_z]]), rtol=1e-12)


def test_linear_transmission_steps_like_the_site_model():
    state = air_state([[0, 0, 5.0]], rpy=[[0.3, -0.2, 0.5]], w_B=[[0.5, -0.3, 0.2]])
    runs = []
    for linear in (True, False):
        env, task = make_env(state, linear=linear, rotor_rpm="hover",
                             effects=("body_drag", "rotor_inertia", "ground_effect"))
        cmd = np.array([3100.0, 2600.0, 2900.0, 2700.0])
        for _ in range(50):
            env.step(cmd)
        s = task.view.state(env.physics)
        runs.append(np.concatenate([s.p_W, s.q_WB, s.v_W, s.w_B], axis=1))
    # Same forces applied two ways; they differ only in floating-point summation order.
    np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-10)


def test_team_step_equals_each_drone_stepped_alone():
    p = np.array([[0, 0, 5.0], [20, 0, 6.0], [0, 20, 7.0]])
    rpy = np.array([[0.1, 0.0, 0.0], [0.0, -0.2, 0.3], [0.05, 0.05, -1.0]])
    cmds = np.array([[3000, 2800, 2900, 2700], [2700, 2750, 2800, 2850], [2900, 2900, 2600, 2600.]])
    state = air_state(p, rpy)
    effects = ("body_drag", "rotor_inertia", "ground_effect")
    env, task = make_env(state, rotor_rpm="hover", effects=effects)
    for _ in range(100):
        env.step(cmds.ravel())
    team = task.view.state(env.physics)
    for i in range(3):
        env1, task1 = make_env(air_state(p[i:i + 1], rpy[i:i + 1]), rotor_rpm="hover",
                               effects=effects)
        for _ in range(100):
            env1.step(cmds[i])
        alone = task1.view.state(env1.physics)
        # Identical up to round-off: numpy's SIMD lanes may order one sum differently (1 ulp).
        np.testing.assert_allclose(team.p_W[i], alone.p_W[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(team.q_WB[i], alone.q_WB[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(team.v_W[i], alone.v_W[0], rtol=0, atol=1e-12)


def test_closed_loop_converges_at_first_order_in_dt():
    """Semi-implicit Euler is first order: halving dt halves the trajectory error."""
    import dataclasses

    from mjquad import sim
    from mjquad.io import scenario

    base = scenario.load("hover")
    z = {}
    for dt in (0.005, 0.0025, 0.00125):
        sc = dataclasses.replace(base, duration_s=4.0,
                                 physics=dataclasses.replace(base.physics, timestep_s=dt))
        z[dt] = sim.run(sc).trajectory.p_W[:, 0, 2]
    e1 = np.abs(z[0.005] - z[0.00125]).max()
    e2 = np.abs(z[0.0025] - z[0.00125]).max()
    # Richardson: e(dt) = C dt  =>  e(4h)/e(2h) = (4h - h)/(2h - h) = 3 against the finest run.
    assert e1 / e2 == pytest.approx(3.0, rel=0.15)
    # And the default 5 ms step stays within 1 cm of the converged climb to 5 m.
    assert e1 * 4 / 3 < 0.01
