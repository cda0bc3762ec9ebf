"""Sensors and wind: noise statistics, seeds, gust timing, gyro drift, turbulence, drag."""

import dataclasses

import numpy as np
import pytest

from mjquad import sim
from mjquad.io import scenario
from mjquad.physics.rotations import euler_zyx
from mjquad.physics.sensors import SensorSuite
from mjquad.physics.wind import DrydenTurbulence, GustWind
from tests.util import air_state


def _suite(seed, state, sigma=0.05, **kw):
    s = SensorSuite(control_dt_s=0.01, altitude_noise_std_m=sigma, **kw)
    s.reset(np.random.default_rng(seed), state)
    return s


def test_altitude_noise_matches_its_sigma():
    state = air_state(np.tile([0.0, 0.0, 5.0], (4, 1)))
    s = _suite(11, state)
    z = np.array([s.measure(state, np.zeros((4, 4))).p_W[:, 2] for _ in range(5000)]).ravel()
    e = z - 5.0
    n = e.size
    assert abs(e.mean()) < 4 * 0.05 / np.sqrt(n)  # 4 sigma of the sample mean
    assert abs(e.var() / 0.05**2 - 1.0) < 4 * np.sqrt(2.0 / n)  # 4 sigma of the variance
    assert np.all(s.measure(state, np.zeros((4, 4))).p_W[:, :2] == 0.0)  # only z is noisy


def test_same_seed_same_noise():
    state = air_state(np.tile([0.0, 0.0, 5.0], (4, 1)))
    a, b, c = _suite(3, state), _suite(3, state), _suite(4, state)
    za = [a.measure(state, np.zeros((4, 4))).p_W[:, 2] for _ in range(10)]
    zb = [b.measure(state, np.zeros((4, 4))).p_W[:, 2] for _ in range(10)]
    zc = [c.measure(state, np.zeros((4, 4))).p_W[:, 2] for _ in range(10)]
    np.testing.assert_array_equal(za, zb)
    assert not np.allclose(za, zc)


def test_whole_runs_repeat_under_a_seed():
    sc = dataclasses.replace(scenario.load("noise"), duration_s=5.0)
    r1, r2 = sim.run(sc), sim.run(sc)
    np.testing.assert_array_equal(r1.trajectory.z_meas_m, r2.trajectory.z_meas_m)
    np.testing.assert_array_equal(r1.trajectory.p_W, r2.trajectory.p_W)
    r3 = sim.run(sc, seed=1)
    assert not np.array_equal(r1.trajectory.z_meas_m, r3.trajectory.z_meas_m)


def test_gust_timing_follows_period_and_duration():
    g = GustWind(8.0, (0.0, 0.0, 1.0), period_s=10.0, duration_s=2.0)
    samples = {0.0: 0, 9.999: 0, 10.0: 1, 11.999: 1, 12.0: 0, 19.99: 0, 20.0: -1, 21.5: -1,
               22.0: 0, 30.0: 1, 40.5: -1}
    for t, sign in samples.items():
        assert g.sign(t) == sign, t
    np.testing.assert_allclose(g(11.0, np.zeros((2, 3))), [[0, 0, 8.0]] * 2)
    assert g.gust_windows(35.0) == [(10.0, 12.0, 1.0), (20.0, 22.0, -1.0), (30.0, 32.0, 1.0)]


def test_gyro_integration_drifts_at_the_rate_of_its_bias():
    base = scenario.load("hover")
    bias = 0.01  # rad/s about z
    sc = dataclasses.replace(base, duration_s=10.0,
                             sensors=scenario.Sensors(gyro_bias_radps=(0.0, 0.0, bias)))
    built = sim.build(sc)
    sim.execute(built)
    task = built.task
    est = euler_zyx(task.parts.sensors.q_est)[0, 2]
    true = euler_zyx(task.view.state(built.env.physics).q_WB)[0, 2]
    # The estimate integrates the bias: it leads the truth by bias * t (t = 10 s, the final
    # propagation included), so the controller turns the vehicle by -bias * t.
    assert est - true == pytest.approx(bias * 10.0, abs=2e-3)
    assert true == pytest.approx(-bias * 10.0, abs=0.01)


def test_dryden_turbulence_statistics():
    turb = DrydenTurbulence(10.0, (1.0, 0.0, 0.0), altitude_m=10.0)
    turb.reset(np.random.default_rng(5), 1)
    dt, steps = 0.01, 200000
    u = np.empty((steps, 3))
    v = np.zeros((1, 3))
    for k in range(steps):
        turb.step(dt, v)
        u[k] = turb.gust[0]
    # Stationary std of the Gauss-Markov recursion: sigma / sqrt(1 - a/2), a = V dt / L.
    a = np.clip(10.0 * dt / turb.L_m, 0, 1)
    expected = turb.sigma / np.sqrt(1 - a / 2)
    np.testing.assert_allclose(u.std(axis=0), expected, rtol=0.1)
    # Correlation time L / V: autocorrelation e^-1 at that lag (vertical axis, L = h).
    lag = int(round(turb.L_m[2] / 10.0 / dt))
    x = u[:, 2] - u[:, 2].mean()
    rho = float(np.mean(x[:-lag] * x[lag:]) / x.var())
    assert rho == pytest.approx(np.exp(-1.0), abs=0.1)
    np.testing.assert_allclose(turb(0.0, np.zeros((1, 3)))[0], turb.mean_W + u[-1] @ turb.axes)


@pytest.mark.slow
def test_wind_acts_through_the_drag_model():
    r = sim.run(scenario.load("wind"))
    tr = r.trajectory
    k = int(np.searchsorted(tr.t_s, 11.0))  # inside the first (upward) gust
    v_rel = tr.v_W[k, 0] - tr.wind_W[k, 0]
    coef = 0.5 * 1.293 * 0.0066
    # Near level hover the body axes are the world axes: F = -1/2 rho C A v_rel |v_rel|.
    np.testing.assert_allclose(tr.drag_W[k, 0], -coef * v_rel * np.abs(v_rel), rtol=0.02,
                               atol=1e-4)
    assert tr.drag_W[k, 0, 2] > 0.3  # 10 m/s upward gust lifts the vehicle by ~0.4 N
    g = r.metrics["drones"][0]["gusts"]
    assert len(g["per_gust"]) == 5
    for gust in g["per_gust"]:
        assert gust["peak_deviation_m"] > 0.05
        assert gust["recovery_time_s"] is not None and gust["recovery_time_s"] < 8.0
    # Opposite gusts push opposite ways.
    z = tr.p_W[:, 0, 2] - tr.p_ref_W[:, 0, 2]
    up, down = (tr.t_s > 11.5) & (tr.t_s < 12.0), (tr.t_s > 21.5) & (tr.t_s < 22.0)
    assert z[up].mean() > 0.1 and z[down].mean() < -0.1


def test_noise_scenario_reports_the_true_altitude_noise():
    r = sim.run(scenario.load("noise"))
    alt = r.metrics["drones"][0]["altitude"]
    assert r.status == "completed"
    # The controller filters 5 cm sensor noise through the loop: the true altitude moves less
    # than the sensor noise but more than a noise-free hover (< 1 mm).
    assert 0.001 < alt["noise_std_m"] < 0.05
    meas = r.trajectory.z_meas_m[:, 0] - r.trajectory.p_W[:, 0, 2]
    assert np.std(meas) == pytest.approx(0.05, rel=0.1)
