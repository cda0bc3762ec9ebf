"""Mixer: geometry-derived matrix, exact round trip, documented saturation priority."""

import numpy as np
import pytest

from mjquad.control.base import Controller
from mjquad.physics import thrust
from mjquad.physics.mixer import Mixer
from tests.util import air_state, make_env


@pytest.fixture(scope="module")
def mixer():
    _, task = make_env(air_state([[0, 0, 10.0]]))
    return Mixer(task.params)


def test_matrix_follows_the_geometry(mixer):
    p = mixer.params
    l, k = p.arm_length_m, p.drag_ratio_m
    # Rotors 1 front, 2 left, 3 back, 4 right; spins +, -, +, -.
    expected = np.array([[1, 1, 1, 1], [0, l, 0, -l], [-l, 0, l, 0], [-k, k, -k, k]])
    np.testing.assert_allclose(mixer.matrix, expected, atol=1e-12)


def test_round_trip_is_exact_inside_the_limits(mixer):
    rng = np.random.default_rng(0)
    T = rng.uniform(1.0, 9.0, size=(200, 4))
    U = mixer.u_from_thrust(T)
    np.testing.assert_allclose(mixer.thrust_from_u(U), T, rtol=1e-12, atol=1e-12)
    speeds = mixer.speeds_from_u(U)
    np.testing.assert_allclose(thrust.evaluate(mixer.params.thrust_poly, speeds), T, atol=1e-9)
    assert mixer.saturations == 0


def test_yaw_is_given_up_first(mixer):
    hover = mixer.params.hover_thrust_n
    u = np.array([[4 * hover, 0.0, 0.0, 10.0]])  # an impossible yaw moment
    T = mixer.thrust_from_u(u)
    achieved = mixer.u_from_thrust(T)[0]
    assert achieved[0] == pytest.approx(4 * hover)  # collective kept
    np.testing.assert_allclose(achieved[1:3], 0.0, atol=1e-12)  # no roll/pitch introduced
    assert 0 < achieved[3] < 10.0  # yaw reduced
    assert np.all(T >= mixer.t_min - 1e-12) and np.all(T <= mixer.t_max + 1e-12)


def test_roll_pitch_kept_before_yaw(mixer):
    hover = mixer.params.hover_thrust_n
    u = np.array([[4 * hover, 0.3, 0.0, 0.2]])
    achieved = mixer.u_from_thrust(mixer.thrust_from_u(u))[0]
    assert achieved[1] == pytest.approx(0.3)
    assert achieved[3] < 0.2
    assert mixer.saturations > 0


class FixedU(Controller):
    """Commands the same U1..U4 every control step."""

    name = "fixed-u"

    def __init__(self, params, u) -> None:
        self.params, self.u = params, np.atleast_2d(np.asarray(u, dtype=float))

    def reset(self, n_drones: int) -> None:
        pass

    def compute(self, meas, ref, dt_s):
        return np.repeat(self.u, meas.p_W.shape[0], axis=0)

    def attitude(self, meas, rpy_d, dt_s):
        return self.u[:, 1:]


def rotors_outside(mixer, u):
    """Rotor commands whose exact thrust (the geometry's inverse, written out: rotors front,
    left, back, right with spins +, -, +, -) lies outside [T(w_min), min(T(w_max), ctrl max)]."""
    p = mixer.params
    l, k = p.arm_length_m, p.drag_ratio_m
    M = np.array([[1, 1, 1, 1], [0, l, 0, -l], [-l, 0, l, 0], [-k, k, -k, k]])
    T = np.linalg.solve(M, np.asarray(u, dtype=float).T).T
    lo = thrust.evaluate(p.thrust_poly, p.speed_range_rpm[0])
    hi = min(thrust.evaluate(p.thrust_poly, p.speed_range_rpm[1]), p.thrust_max_n)
    return int(np.count_nonzero((T < lo) | (T > hi)))


@pytest.mark.parametrize("u_fn,must", [
    (lambda h: [4 * h, 0.0, 0.0, 10.0], True),  # 10 N m of yaw: about 100 N per rotor
    (lambda h: [4 * h, 0.8, 0.0, 0.0], True),  # roll: T4 = 1.59 - 0.8 / (2 l) = -0.15 N
    (lambda h: [4 * h, 0.3, -0.2, 0.02], False),  # inside every rotor's range
])
def test_saturation_counters_count_what_the_rotors_cannot_give(u_fn, must):
    """The counters count before any clamp: a command whose exact allocation needs a thrust
    outside a rotor's range is a rotor-speed saturation (the inverse thrust map after the
    mixer's clamp never sees one) and a mixer saturation (the priority scaling acts); a
    command inside the range counts nothing. Through the task, 10 control steps."""
    env, task = make_env(air_state([[0, 0, 10.0]]), rotor_rpm="hover", duration=1.0,
                         controller=lambda p: FixedU(p, u_fn(p.hover_thrust_n)))
    u = np.array([u_fn(task.params.hover_thrust_n)])
    n_out = rotors_outside(task.mixer, u)
    assert (n_out > 0) == must
    for _ in range(10):
        env.step(np.zeros(0))
    assert task.rotors.speed_saturations == 10 * n_out
    assert task.mixer.rotor_saturations == 10 * n_out
    assert task.mixer.saturations == (10 if must else 0)
    assert np.all(task.rotors.cmd_rpm <= task.params.speed_range_rpm[1])


def test_a_drone_whose_motors_are_cut_saturates_nothing(mixer):
    """Its controller still commands (a falling drone asks for full thrust), but no rotor of
    it flies: only the active drones' saturations count."""
    hover = mixer.params.hover_thrust_n
    u = np.array([[4 * hover, 0.0, 0.0, 10.0]] * 2)
    before = (mixer.saturations, mixer.rotor_saturations)
    mixer.thrust_from_u(u, active=np.array([True, False]))
    assert mixer.saturations - before[0] == 1
    assert mixer.rotor_saturations - before[1] == rotors_outside(mixer, u[:1]) == 4


@pytest.mark.parametrize("n", [1, 7, 100])
def test_compiled_rotor_commands_equal_the_numpy_clip_and_count(n, mixer):
    """RotorBank.command: the compiled clip gives numpy's bits and the same saturation count,
    with commands inside, below and above the range, exactly at its ends, and NaN."""
    from mjquad.physics.rotor import RotorBank

    lo, hi = mixer.params.speed_range_rpm
    rng = np.random.default_rng(n)
    banks = [RotorBank(mixer.params, n, 0.005, compiled=c) for c in (True, False)]
    for k in range(20):
        cmd = rng.uniform(lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo), (n, 4))
        if k % 4 == 0:
            cmd = np.clip(cmd, lo, hi)  # nothing to clip
        cmd.flat[rng.integers(0, 4 * n, 3)] = [lo, hi, hi + 1e-10]
        if k == 7:
            cmd[0, 0] = np.nan
        for bank in banks:
            bank.command(cmd.copy())
        np.testing.assert_array_equal(banks[0].cmd_rpm, banks[1].cmd_rpm)
        assert banks[0].speed_saturations == banks[1].speed_saturations
    assert banks[0].speed_saturations > 0
