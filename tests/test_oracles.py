"""Oracles that catch sign and frame errors: each law against the model it was derived from,
each map against an independent evaluation (MuJoCo's own dynamics or a finite difference)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjquad import sim
from mjquad.control.base import desired_attitude
from mjquad.physics import thrust
from mjquad.physics.rotations import euler_rates, euler_zyx, quat_from_euler_zyx, quat_to_rotmat
from mjquad.state import Measurement
from tests.util import air_state, make_env

RNG = np.random.default_rng(2024)


@pytest.fixture(scope="module")
def params():
    _, task = make_env(air_state([[0, 0, 10.0]]))
    return task.params


def _measurement(rates, rotor_rpm, n):
    """Level attitude (Euler rates = body rates there), the given rates and rotor speeds."""
    return Measurement(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), rates, rates,
                       rotor_rpm)


def test_thrust_direction_inversion_points_the_body_z_axis_along_the_force(params):
    """R(phi_d, theta_d, psi) e3 is parallel to the commanded force for random forces and
    headings (model.md 4.2): the inversion must use the heading, not yaw 0."""
    n = 400
    a = RNG.uniform(-4, 4, (n, 3))
    yaw = RNG.uniform(-np.pi, np.pi, n)
    f_z, phi, theta = desired_attitude(a.copy(), yaw, params, max_tilt_rad=1.5)
    R = quat_to_rotmat(quat_from_euler_zyx(np.column_stack([phi, theta, yaw])))
    f = params.mass_kg * (a + [0.0, 0.0, params.gravity_mps2])
    unit = f / np.linalg.norm(f, axis=1, keepdims=True)
    np.testing.assert_allclose(R[:, :, 2], unit, atol=1e-12)
    np.testing.assert_allclose(f_z, f[:, 2], rtol=1e-12)


@pytest.mark.parametrize("preset", ["default", "paper"])
def test_fl_pd_cancels_the_gyroscopic_coupling_of_the_seed_model(params, preset):
    """Seed eq 45 with the FL-PD law of eq 55-64: x_dd = a (x_j x_k) + U / I leaves only the
    linear PD part, whatever the coupling products (yaw rates of 3 rad/s here)."""
    n = 200
    ctrl = sim.make_controller("pid", preset, params)
    ctrl.reset(n)
    rates = RNG.uniform(-3, 3, (n, 3))
    rpy_d = RNG.uniform(-0.3, 0.3, (n, 3))
    meas = _measurement(rates, np.full((n, 4), 2800.0), n)
    u = ctrl.attitude(meas, rpy_d, 0.01)
    I = np.asarray(params.inertia_kgm2)
    a = np.array([(I[1] - I[2]) / I[0], (I[2] - I[0]) / I[1], (I[0] - I[1]) / I[2]])
    coupling = rates[:, [1, 0, 0]] * rates[:, [2, 2, 1]]
    x_dd = a * coupling + u / I
    linear = (ctrl.c_rate * rates + ctrl.c_angle * rpy_d) / I  # the law without coupling
    np.testing.assert_allclose(x_dd, linear, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("preset", ["default", "integral"])
def test_backstepping_makes_the_model_follow_its_virtual_control(params, preset):
    """Rigid body with spinning rotors (model.md 3, SEED eq 45): I w_dot = U - w x (I w) -
    w x h, h = Jr sum(s_i Omega_i) e3. Backstepping's U = I (v - f) must leave w_dot = v, for
    yaw rates of 3 rad/s and unequal rotor speeds (h != 0)."""
    n = 200
    ctrl = sim.make_controller("backstepping", preset, params)
    ctrl.reset(n)
    rates = RNG.uniform(-3, 3, (n, 3))
    rpm = RNG.uniform(1500, 4500, (n, 4))
    rpy_d = RNG.uniform(-0.3, 0.3, (n, 3))
    meas = _measurement(rates, rpm, n)
    e = rpy_d  # measured angles are zero
    if preset == "default":
        z2 = rates - ctrl.att_a * e
        v = e - ctrl.att_a * (z2 + ctrl.att_a * e) - ctrl.att_b * z2
    else:
        v = ctrl.kp_int * e + ctrl.ki_int * (e * 0.01) - ctrl.kd_int * rates
    u = ctrl.attitude(meas, rpy_d, 0.01)
    I = np.asarray(params.inertia_kgm2)
    H = params.rotor_inertia_kgm2 * (2 * np.pi / 60) * (rpm @ params.spin)
    h = np.column_stack([np.zeros(n), np.zeros(n), H])
    w_dot = (u - np.cross(rates, rates * I) - np.cross(rates, h)) / I
    np.testing.assert_allclose(w_dot, v, rtol=1e-9, atol=1e-9)


def test_euler_rates_are_the_derivative_of_the_euler_angles():
    """euler_rates(rpy, w_B) against a central difference of euler_zyx along the rotation
    q(t) = q0 exp(w_B t / 2); the difference error is O(h^2) (h = 1e-5 s: < 1e-8)."""
    n = 100
    rpy = RNG.uniform([-1.2, -1.2, -3], [1.2, 1.2, 3], (n, 3))
    w = RNG.uniform(-2, 2, (n, 3))
    q0 = quat_from_euler_zyx(rpy)
    h = 1e-5

    def rotate(q, dt):
        angle = np.linalg.norm(w, axis=1, keepdims=True) * dt
        axis = w / np.linalg.norm(w, axis=1, keepdims=True)
        dq = np.column_stack([np.cos(angle / 2), np.sin(angle / 2) * axis])
        out = np.empty_like(q)
        for i in range(n):
            mujoco.mju_mulQuat(out[i], q[i], dq[i])
        return out

    d = (euler_zyx(rotate(q0, h)) - euler_zyx(rotate(q0, -h))) / (2 * h)
    d = (d + np.pi / h) % (2 * np.pi / h) - np.pi / h  # yaw wrap
    np.testing.assert_allclose(euler_rates(rpy, w), d, atol=1e-6)


def test_the_mixer_commands_the_wrench_mujoco_applies():
    """Random U1..U4 through the mixer and the thrust polynomial into MuJoCo: the vehicle's
    acceleration must be U1 / m - g and its angular acceleration U2..U4 / I (level, at rest,
    no aerodynamics): the rows, the spins and the drag-torque signs checked by the physics."""
    env, task = make_env(air_state([[0, 0, 10.0]]))
    p = task.params
    I = np.asarray(p.inertia_kgm2)
    for _ in range(20):
        hover = p.mass_kg * p.gravity_mps2
        u = np.array([[hover * RNG.uniform(0.8, 1.3), *RNG.uniform(-0.3, 0.3, 2),
                       RNG.uniform(-0.05, 0.05)]])
        T = task.mixer.thrust_from_u(u)
        task.rotors.reset(thrust.invert(p.thrust_poly, T))
        task.apply_rotor_forces(env.physics)
        mujoco.mj_forward(env.physics.model.ptr, env.physics.data.ptr)
        qacc = env.physics.data.qacc[task.view.qvel_idx[0]]
        np.testing.assert_allclose(qacc[2], u[0, 0] / p.mass_kg - p.gravity_mps2, atol=1e-9)
        np.testing.assert_allclose(qacc[3:] * I, u[0, 1:], atol=1e-9)
