"""The whole wrench on a tilted, spinning, translating vehicle in wind, with unequal and
accelerating rotors, against a Newton-Euler evaluation of the model written out here.

Every level or still-air test is blind to frame mistakes: a drag force left in the wrong frame
or a torque not rotated to world changes nothing when R = I or v = 0. Here R is far from I
(rpy = (0.4, -0.3, 1.0)), the air-relative velocity and the body rates have three non-zero
components, and each rotor runs at its own speed towards its own command.
"""

from __future__ import annotations

import numpy as np
import pytest

from mjquad.physics import thrust
from mjquad.physics.wind import ConstantWind
from tests.util import air_state, make_env

RPY = np.array([0.4, -0.3, 1.0])
V_W = np.array([1.5, -2.0, 0.7])  # m/s
W_B = np.array([0.8, -1.2, 2.5])  # rad/s
WIND_W = np.array([3.0, 4.0, -2.0])  # m/s
SPEED_RPM = np.array([2600.0, 3100.0, 2900.0, 3400.0])
CMD_RPM = np.array([3300.0, 2500.0, 3600.0, 2800.0])
RHO = 1.293
# The documented spins (models/os4.xml): rotors 1 and 3 counter-clockwise seen from above
# (angular velocity +z), 2 and 4 clockwise. Written here, not read from the model.
SPIN = np.array([1.0, -1.0, 1.0, -1.0])
RPM = 2.0 * np.pi / 60.0


def rotation_zyx(rpy: np.ndarray) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi): body to world."""
    (cf, sf), (ct, st), (cp, sp) = ((np.cos(a), np.sin(a)) for a in rpy)
    Rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1]])
    Ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    Rx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    return Rz @ Ry @ Rx


def newton_euler(p) -> tuple[np.ndarray, np.ndarray]:
    """(a_W, w_dot_B) of model.md 2.5 for the state above: rotor thrusts T_i along the body z
    at the hubs, drag torques -s_i k T_i e_z, quadratic body drag on R^T (v - wind), rotor
    momentum h = Jr sum s_i Omega_i e_z with the torques -w x h and -Jr sum s_i Omega_dot_i e_z,
    Omega_dot = (cmd - Omega) / tau; then m a = R F_B + m g and I w_dot = tau - w x I w."""
    R = rotation_zyx(RPY)
    e3 = np.array([0.0, 0.0, 1.0])
    T = np.minimum(thrust.evaluate(p.thrust_poly, SPEED_RPM), p.thrust_max_n)
    v_B = R.T @ (V_W - WIND_W)
    F_B = T.sum() * e3 - 0.5 * RHO * np.asarray(p.body_drag_area_m2) * v_B * np.abs(v_B)
    tau_B = sum(np.cross(r, T_i * e3) for r, T_i in zip(p.rotor_pos_B, T, strict=True))
    tau_B = tau_B - p.drag_ratio_m * (SPIN * T).sum() * e3
    h = p.rotor_inertia_kgm2 * RPM * (SPIN @ SPEED_RPM) * e3
    omega_dot = (CMD_RPM - SPEED_RPM) / p.motor_time_constant_s
    tau_B = tau_B - np.cross(W_B, h) - p.rotor_inertia_kgm2 * RPM * (SPIN @ omega_dot) * e3
    I = np.asarray(p.inertia_kgm2)
    a_W = R @ F_B / p.mass_kg - np.array([0.0, 0.0, p.gravity_mps2])
    w_dot = (tau_B - np.cross(W_B, I * W_B)) / I
    return a_W, w_dot


@pytest.mark.parametrize("linear", [True, False])
@pytest.mark.parametrize("fused", [True, False])
def test_wrench_at_a_tilted_attitude_matches_newton_euler(fused, linear):
    """MuJoCo's qacc after the task applied one physics step's forces (fused kernel and numpy
    reference path; thrust through xfrc_applied or through the site actuators) equals the
    Newton-Euler evaluation: the forces, torques and their frames, the spins and the rotor
    momentum terms all enter. Free joint with the CoM at the body origin: qacc[:3] is the
    world acceleration, qacc[3:] the body-frame angular acceleration."""
    env, task = make_env(air_state([[0.5, -0.3, 10.0]], rpy=[RPY], v_W=[V_W], w_B=[W_B]),
                         effects=("body_drag", "rotor_inertia"), wind=ConstantWind(
                             float(np.linalg.norm(WIND_W)), tuple(WIND_W)),
                         air_density=RHO, fused=fused, linear=linear)
    p = task.params
    assert np.all(SPEED_RPM < p.speed_range_rpm[1]) and np.all(CMD_RPM < p.speed_range_rpm[1])
    physics = env.physics
    task.rotors.reset(SPEED_RPM[None].copy())
    task.rotors.command(CMD_RPM[None].copy())
    task.before_substep(physics, None, None)
    physics.forward()
    qacc = physics.data.qacc[task.view.qvel_idx[0]]
    a_W, w_dot = newton_euler(p)
    # Scale: |a| ~ 10 m/s^2, |w_dot| ~ 100 rad/s^2; round-off of the chain is ~1e-12.
    np.testing.assert_allclose(qacc[:3], a_W, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qacc[3:], w_dot, rtol=0, atol=1e-8)
    # The rotors moved on by one exact motor-lag step (model.md 2.7).
    a = np.exp(-physics.model.opt.timestep / p.motor_time_constant_s)
    np.testing.assert_allclose(task.rotors.speed_rpm[0], CMD_RPM + (SPEED_RPM - CMD_RPM) * a,
                               rtol=1e-12)


@pytest.mark.parametrize("fused", [True, False])
def test_logged_drag_is_the_force_applied_in_the_world_frame(fused):
    """The log's drag_W is the body drag the step applied, rotated with the attitude it was
    applied at (the step's start: RPY), not the attitude after the step: with the vehicle
    turning at |w_B| ~ 2.9 rad/s the two differ by ~0.6 % of the force over one 2 ms step."""
    env, task = make_env(air_state([[0.5, -0.3, 10.0]], rpy=[RPY], v_W=[V_W], w_B=[W_B]),
                         effects=("body_drag",), wind=ConstantWind(
                             float(np.linalg.norm(WIND_W)), tuple(WIND_W)),
                         air_density=RHO, fused=fused, dt=0.002, control_dt=0.002)
    env.step(SPEED_RPM.copy())
    R = rotation_zyx(RPY)
    v_B = R.T @ (V_W - WIND_W)
    drag_W = R @ (-0.5 * RHO * np.asarray(task.params.body_drag_area_m2) * v_B * np.abs(v_B))
    # |drag| ~ 0.5 N: round-off of the chain is ~1e-16 N.
    np.testing.assert_allclose(task.log.freeze().drag_W[0, 0], drag_W, rtol=0, atol=1e-13)
