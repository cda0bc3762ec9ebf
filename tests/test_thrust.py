"""The thrust-RPM polynomial against the seed's Table 2 and the model file."""

import mujoco
import numpy as np
import pytest

from mjquad.physics import thrust
from mjquad.resources import os4_model_path, thrust_table_path


@pytest.fixture(scope="module")
def table():
    return thrust.load_table(thrust_table_path())


@pytest.fixture(scope="module")
def fit(table):
    return thrust.fit(table)


def test_table_is_the_seeds_table_2(table):
    assert table.speed_rpm.tolist() == [2196, 2790, 3600, 4250, 4880, 5500, 6075, 6575, 6800,
                                        6850]
    assert table.thrust_n[0] == 0.98 and table.thrust_n[-1] == 11.172


def test_fit_reproduces_table_within_its_residual(table, fit):
    residual = thrust.evaluate(np.array(fit.coefficients), table.speed_rpm) - table.thrust_n
    assert np.sqrt(np.mean(residual**2)) == pytest.approx(fit.rms_residual_n)
    # The quadratic-cubic fit is within 0.18 N RMS (the free quadratic reaches 0.15 N) and no
    # point is off by more than 0.36 N (3.3 % of full scale).
    assert fit.rms_residual_n < 0.18
    assert np.max(np.abs(residual)) < 0.36


def test_model_file_carries_the_fitted_coefficients(fit):
    model = mujoco.MjModel.from_xml_path(str(os4_model_path()))
    c_file = np.array(model.numeric("thrust_poly").data)
    # os4.xml stores 8 significant digits.
    np.testing.assert_allclose(c_file, fit.coefficients, rtol=1e-7, atol=0)


def test_polynomial_is_physical_down_to_zero(fit):
    c = np.array(fit.coefficients)
    w = np.linspace(0.0, 6850.0, 10001)
    t = thrust.evaluate(c, w)
    assert t[0] == 0.0
    assert np.all(t >= 0.0)
    assert np.all(np.diff(t) > 0.0)


def test_inverse_round_trip(fit):
    c = np.array(fit.coefficients)
    w = np.linspace(0.0, 6850.0, 1001)
    t = thrust.evaluate(c, w)
    np.testing.assert_allclose(thrust.invert(c, t), w, atol=1e-6)
    fast = thrust.Inverse(c, 6850.0)
    np.testing.assert_allclose(fast(t), w, atol=1e-6)
    assert fast(np.array([1e3]))[0] == 6850.0  # beyond the range saturates at w_max


def test_hover_speed(fit):
    c = np.array(fit.coefficients)
    w_h = float(thrust.invert(c, 0.65 * 9.81 / 4))
    assert thrust.evaluate(c, w_h) == pytest.approx(0.65 * 9.81 / 4, rel=1e-12)
    assert 2196 < w_h < 6850  # inside the measured range


def test_bad_table_is_named(tmp_path):
    bad = tmp_path / "t.csv"
    bad.write_text("rpm,thrust_n\n100,1\n50,2\n")
    with pytest.raises(ValueError, match="t.csv.*increasing"):
        thrust.load_table(bad)
    bad.write_text("rpm,thrust_n\n100,abc\n200,2\n")
    with pytest.raises(ValueError, match="not a number"):
        thrust.load_table(bad)
