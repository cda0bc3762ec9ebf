"""Mixer: geometry-derived matrix, exact round trip, documented saturation priority."""

import numpy as np
import pytest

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
    from mjquad.physics import thrust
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
