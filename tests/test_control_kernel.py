"""The compiled control step (mjquad.control.kernel, mjquad.physics.compiled) equals the numpy
reference: U, integrals and command-filter states over several steps, rotor commands and
saturation counters, Euler angles and rates, on random states, references and gains, for
both controllers and every option the gain files allow (variants, readings, filter axes off,
one gain set or one per drone)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mjquad.control.backstepping import BacksteppingController, BacksteppingGains
from mjquad.control.pid import PIDController, PIDGains
from mjquad.io import gains as gains_mod
from mjquad.physics import compiled, rotations
from mjquad.physics.mixer import Mixer
from mjquad.physics.sensors import PerfectSensors
from mjquad.state import Measurement, Reference, TeamState
from tests.util import air_state, make_env

TOL = dict(rtol=1e-12, atol=1e-12)
SIZES = (1, 2, 3, 17)


@pytest.fixture(scope="module")
def params():
    _, task = make_env(air_state([[0, 0, 10.0]]))
    return task.params


def random_meas(rng, n: int, tilt: float = 0.3) -> Measurement:
    rpy = rng.normal(0.0, tilt, (n, 3))
    rpy[:, 2] = rng.uniform(-4.0, 4.0, n)
    return Measurement(rng.normal(0, 2, (n, 3)), rng.normal(0, 2, (n, 3)), rpy,
                       rng.normal(0, 1, (n, 3)), rng.normal(0, 1, (n, 3)),
                       rng.uniform(500.0, 6000.0, (n, 4)))


def random_ref(rng, n: int) -> Reference:
    return Reference(rng.normal(0, 2, (n, 3)), rng.normal(0, 2, (n, 3)),
                     rng.normal(0, 4, (n, 3)), rng.uniform(-7.0, 7.0, n))


def jitter(rng, g, names: tuple[str, ...]):
    """``g`` with each named gain (scalar or tuple) scaled by a random factor in [0.5, 2]."""
    out = {}
    for name in names:
        v = getattr(g, name)
        k = rng.uniform(0.5, 2.0, np.shape(v))
        out[name] = tuple(float(x) for x in np.asarray(v) * k) if np.ndim(v) else float(v * k)
    return dataclasses.replace(g, **out)


PID_JITTER = ("K", "W", "z_kp", "z_kd", "z_ki", "xy_kp", "xy_kd", "xy_ki", "z_int_limit_m_s",
              "xy_int_limit_m_s", "int_band_m")
BS_JITTER = ("alpha", "k1", "k2", "c1", "c2", "int_limit_rad_s")


def pid_cases(rng) -> list:
    cases = [gains_mod.load("pid", p) for p in ("default", "paper", "paper_rate", "tuned")]
    cases.append(dataclasses.replace(jitter(rng, cases[0], PID_JITTER), xy_ki=0.3))
    return cases


def bs_cases(rng) -> list:
    cases = [gains_mod.load("backstepping", p) for p in ("default", "integral", "tuned")]
    for g in cases[:2]:
        cases.append(dataclasses.replace(g, reference_filter_radps=(0.0, 6.0, 0.0)))
        cases.append(dataclasses.replace(jitter(rng, g, BS_JITTER),
                                         reference_filter_radps=(3.0, 0.0, 30.0)))
    return cases


def _pair(cls, params, gains):
    fast, ref = cls(params, gains, compiled=True), cls(params, gains, compiled=False)
    assert fast.compiled and not ref.compiled
    return fast, ref


def _run_both(fast, ref, n, rng, steps=6, dt=0.01):
    fast.reset(n)
    ref.reset(n)
    for _ in range(steps):
        meas, r = random_meas(rng, n), random_ref(rng, n)
        u_fast, u_ref = fast.compute(meas, r, dt), ref.compute(meas, r, dt)
        np.testing.assert_allclose(u_fast, u_ref, **TOL)
        np.testing.assert_allclose(fast.integral, ref.integral, **TOL)
    return u_fast, u_ref


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("per_drone", [False, True])
def test_pid_kernel_equals_the_numpy_controller(params, n, per_drone):
    rng = np.random.default_rng(n + 100 * per_drone)
    for g in pid_cases(rng):
        gains = [jitter(rng, g, PID_JITTER) for _ in range(n)] if per_drone else g
        _run_both(*_pair(PIDController, params, gains), n, rng)


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("per_drone", [False, True])
def test_backstepping_kernel_equals_the_numpy_controller(params, n, per_drone):
    rng = np.random.default_rng(7 + n + 100 * per_drone)
    for g in bs_cases(rng):
        gains = [jitter(rng, g, BS_JITTER) for _ in range(n)] if per_drone else g
        fast, ref = _pair(BacksteppingController, params, gains)
        _run_both(fast, ref, n, rng)
        for a, b in zip(fast.filter.state(n), ref.filter.state(n), strict=True):
            np.testing.assert_allclose(a, b, **TOL)  # started, last command, r, r_d, r_dd
        meas = random_meas(rng, n)
        np.testing.assert_allclose(fast.lyapunov(meas), ref.lyapunov(meas), **TOL)


def test_backstepping_kernel_restarts_the_filter_when_the_team_changes(params):
    """A new team size starts the filter at rest on its command, as the numpy filter does;
    a change of period re-derives the transition."""
    rng = np.random.default_rng(3)
    fast, ref = _pair(BacksteppingController, params, gains_mod.load("backstepping", "default"))
    for n, dt in ((3, 0.01), (3, 0.004), (5, 0.004), (5, 0.01)):
        fast.integral, ref.integral = np.zeros((n, 3)), np.zeros((n, 3))
        for _ in range(3):
            meas, r = random_meas(rng, n), random_ref(rng, n)
            np.testing.assert_allclose(fast.compute(meas, r, dt), ref.compute(meas, r, dt),
                                       **TOL)
            np.testing.assert_allclose(fast.filter.r_dd, ref.filter.r_dd, **TOL)


def test_kernel_converts_inputs_and_falls_back_for_shapes_it_does_not_take(params):
    """Integer inputs are converted; a position broadcast from one row goes to numpy."""
    rng = np.random.default_rng(4)
    for cls, kind in ((PIDController, "pid"), (BacksteppingController, "backstepping")):
        fast, ref = _pair(cls, params, gains_mod.load(kind, "default"))
        fast.reset(4)
        ref.reset(4)
        meas = random_meas(rng, 4)
        r = Reference(np.round(rng.normal(0, 2, (4, 3))).astype(int), np.zeros((4, 3), int),
                      np.zeros((4, 3)), np.zeros(4, int))
        np.testing.assert_allclose(fast.compute(meas, r, 0.01), ref.compute(meas, r, 0.01),
                                   **TOL)
        one = Reference(rng.normal(0, 2, (1, 3)), np.zeros((1, 3)), np.zeros((1, 3)),
                        np.zeros(4))  # one position for the team, broadcast by numpy
        np.testing.assert_allclose(fast.compute(meas, one, 0.01), ref.compute(meas, one, 0.01),
                                   **TOL)


def test_tilted_and_falling_references_hit_every_clip(params):
    """Large errors: tilt limits, the least vertical force and the PID integral limits."""
    rng = np.random.default_rng(5)
    for cls, kind in ((PIDController, "pid"), (BacksteppingController, "backstepping")):
        for g in (gains_mod.load(kind, "default"),):
            fast, ref = _pair(cls, params, g)
            fast.reset(50)
            ref.reset(50)
            for _ in range(5):
                meas, r = random_meas(rng, 50, tilt=1.0), random_ref(rng, 50)
                r = dataclasses.replace(r, p_W=20 * r.p_W, a_W=10 * r.a_W)
                np.testing.assert_allclose(fast.compute(meas, r, 0.05), ref.compute(meas, r, 0.05),
                                           **TOL)
            np.testing.assert_allclose(fast.integral, ref.integral, **TOL)
            if kind == "pid":
                assert np.any(np.abs(ref.integral) > 0)


@pytest.mark.parametrize("n", (1, 2, 5, 40))
def test_mixer_kernel_equals_the_numpy_mixer(params, n):
    """Rotor commands and every saturation counter, inside and outside the thrust range."""
    rng = np.random.default_rng(n)
    fast, ref = Mixer(params, compiled=True), Mixer(params, compiled=False)
    hover = params.hover_thrust_n
    for scale in (0.05, 0.5, 3.0):
        for active in (None, rng.random(n) > 0.3):
            u = np.column_stack([rng.uniform(0.0, 6.0 * hover, n), rng.normal(0, scale, (n, 3))])
            np.testing.assert_allclose(fast.speeds_from_u(u, active=active),
                                       ref.speeds_from_u(u, active=active), **TOL)
            assert fast.last_rotor_saturations == ref.last_rotor_saturations
            assert (fast.saturations, fast.rotor_saturations) == (ref.saturations,
                                                                    ref.rotor_saturations)
    assert ref.saturations > 0 and ref.rotor_saturations > ref.saturations
    ints = np.round(u).astype(int)  # converted for the kernel
    np.testing.assert_allclose(fast.speeds_from_u(ints), ref.speeds_from_u(ints), **TOL)


@pytest.mark.parametrize("n", (1, 2, 3, 64))
def test_euler_kernel_equals_rotations(n):
    rng = np.random.default_rng(n)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[0] = [np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0]  # pitch +90 deg: the clip and the 1e-6 floor
    w = rng.normal(0, 2, (n, 3))
    rpy, rates = compiled.euler_zyx_and_rates(q, w)
    want = rotations.euler_zyx(q)
    np.testing.assert_allclose(rpy, want, **TOL)
    np.testing.assert_allclose(rates, rotations.euler_rates(want, w), rtol=1e-12)


def test_perfect_sensors_compiled_and_reference_agree():
    rng = np.random.default_rng(9)
    state = TeamState(rng.normal(size=(6, 3)), rotations.quat_from_euler_zyx(
        rng.normal(0, 0.5, (6, 3))), rng.normal(size=(6, 3)), rng.normal(size=(6, 3)))
    rpm = rng.uniform(1000, 5000, (6, 4))
    fast, ref = PerfectSensors(), PerfectSensors()
    ref.compiled = False
    a, b = fast.sample(state, rpm), ref.sample(state, rpm)
    for f in dataclasses.fields(a):
        np.testing.assert_allclose(getattr(a, f.name), getattr(b, f.name), **TOL)
    assert a.rotor_speed_rpm is not rpm  # a copy, as the reference takes


def test_kernels_never_compile_in_the_loop():
    """After warm-up every kernel has its one signature and compilation is off: a new
    argument type raises instead of compiling."""
    import mjquad.control.kernel  # noqa: F401  (registers the controller kernels)

    compiled.warm_up()
    assert compiled.warm_up() == 0.0
    for d, _ in compiled.KERNELS:
        assert len(d.signatures) == 1
    with pytest.raises(TypeError):
        compiled.euler_args(np.zeros((2, 4), np.float32), np.zeros((5, 2)))
    assert len(compiled.euler_args.signatures) == 1


def test_summation_helpers_follow_numpy(params):
    """The orders of numpy's small products that the kernels copy (see physics/compiled.py):
    the mixer's products and the rotor momentum through the controllers' paths, for team
    sizes around the one-row / many-row switch."""
    rng = np.random.default_rng(11)
    g = gains_mod.load("backstepping", "default")
    for n in (1, 2, 3, 4, 9, 33, 130):
        fast, ref = _pair(BacksteppingController, params, g)
        _run_both(fast, ref, n, rng, steps=2)
        m_fast, m_ref = Mixer(params, compiled=True), Mixer(params, compiled=False)
        u = np.column_stack([rng.uniform(0, 60, n), rng.normal(0, 1, (n, 3))])
        np.testing.assert_allclose(m_fast.speeds_from_u(u), m_ref.speeds_from_u(u), **TOL)


def test_gain_dataclasses_cover_the_kernel_tables(params):
    """The packed gain tables have the documented widths."""
    from mjquad.control import kernel

    p = PIDController(params, PIDGains("rate", (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0), 1, 1, 0, 1,
                                       1, 0))
    assert p.gain_table.shape == (1, kernel.PID_COLUMNS)
    b = BacksteppingController(params, [BacksteppingGains("integral", (1.0,) * 12)] * 3)
    b.reset(3)
    b.compute(random_meas(np.random.default_rng(0), 3), random_ref(np.random.default_rng(1), 3),
              0.01)
    assert b.gain_table.shape == (3, kernel.BS_COLUMNS)
