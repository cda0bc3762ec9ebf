"""The tuning rollouts' compiled control step against the reference hooks, and the tests'
controller: every row flies its own test, whatever else shares the world."""

import dataclasses

import numpy as np
import pytest

from mjquad import tuning
from mjquad.io import gains
from mjquad.physics.sensors import SensorSuite
from mjquad.tuning.case_control import CaseController
from mjquad.tuning.evaluator import case_terms
from mjquad.tuning.fused import FusedFlight

# The fused step evaluates arcsin, arctan2 and tan with the C library, numpy with SVML: the
# two differ by one ulp (~1e-16 relative) for a few per cent of arguments. A stable closed
# loop does not grow such a difference (the candidates below settle), so over a 4-14 s flight
# the costs, means of squares over hundreds of samples, agree far inside 1e-9; a row that
# flew another row's gains, reference or law would differ at O(1).
REL = 1e-9


def _candidates(ev, k=3, spread=0.15, seed=0):
    x0 = tuning.encode(ev.base, ev.genes)
    rng = np.random.default_rng(seed)
    return np.vstack([x0, x0 + spread * rng.standard_normal((k - 1, len(x0)))])


@pytest.mark.parametrize("controller", ["pid", "backstepping"])
@pytest.mark.parametrize("loop", ["all", "mission"])
def test_fused_costs_equal_the_reference_hooks(controller, loop):
    base = gains.load(controller, "default")
    ref = tuning.Evaluator(controller, loop, base, fused=False)
    fused = tuning.Evaluator(controller, loop, base)
    X = _candidates(ref)
    a, terms_a = ref.costs(X)
    b, terms_b = fused.costs(X)
    assert np.all(terms_a["unstable"] == 0)  # stable candidates: the comparison is tight
    np.testing.assert_allclose(b, a, rtol=REL, atol=1e-12)
    for name in terms_a:
        np.testing.assert_allclose(terms_b[name], terms_a[name], rtol=REL, atol=1e-12,
                                   err_msg=name)


def test_fused_rollout_samples_equal_the_reference_hooks():
    base = gains.load("backstepping", "default")
    ref = tuning.Evaluator("backstepping", "all", base, fused=False)
    fused = tuning.Evaluator("backstepping", "all", base)
    X = _candidates(ref, k=2)
    names = list(ref.tests)
    a, b = ref.rollout(X, names), fused.rollout(X, names)
    np.testing.assert_array_equal(a["t"], b["t"])
    for key in ("y", "error_m", "rate2"):
        np.testing.assert_allclose(b[key], a[key], rtol=1e-9, atol=1e-12, err_msg=key)
    for key in ("failed", "saturated", "step_window"):
        np.testing.assert_array_equal(b[key], a[key], err_msg=key)


@pytest.mark.parametrize("fused", [False, True])
@pytest.mark.parametrize("controller", ["pid", "backstepping"])
def test_each_test_row_flies_as_if_alone(controller, fused):
    """The x step flown beside the attitude tests scores as when flown alone, and so does the
    roll step beside the position tests. With one controller for both kinds of row, the
    attitude law's second call stepped a backstepping candidate's command filter to the
    attitude tests' angles as well, and moved the x test's MSE by 7 %."""
    ev = tuning.Evaluator(controller, "all", gains.load(controller, "default"), fused=fused)
    x0 = tuning.encode(ev.base, ev.genes)[None]
    together = case_terms(ev.rollout(x0, ["altitude", "roll", "yaw", "x"]))
    for col, name in enumerate(["altitude", "roll", "yaw", "x"]):
        alone = case_terms(ev.rollout(x0, [name]))
        for term in ("mse", "overshoot"):
            assert alone[term][0] == pytest.approx(together[term][col], rel=REL, abs=1e-12)


def test_a_world_of_attitude_rows_only():
    ev = tuning.Evaluator("backstepping", "attitude", gains.load("backstepping", "default"))
    ref = tuning.Evaluator("backstepping", "attitude", ev.base, fused=False)
    X = _candidates(ev, k=2, spread=0.05)
    np.testing.assert_allclose(ev.costs(X)[0], ref.costs(X)[0], rtol=REL)


def test_case_controller_checks_its_rows():
    base = gains.load("pid", "default")
    with pytest.raises(ValueError, match="one gain set, one attitude flag and one rpy_d row"):
        CaseController(lambda rows: None, [base, base], np.array([True]), np.zeros((2, 3)))


def test_the_fused_step_refuses_what_it_does_not_reproduce():
    ev = tuning.Evaluator("pid", "altitude", gains.load("pid", "default"))
    ev.costs(_candidates(ev, k=1))
    physics, task, _ = ev.worlds[(1, False)]
    controller = task.parts.controller
    task.parts = dataclasses.replace(task.parts,
                                     sensors=SensorSuite(control_dt_s=task.cdt))
    with pytest.raises(ValueError, match="does not reproduce sensors other than perfect"):
        FusedFlight(physics, task).fly(controller, task.parts.reference, 1)


@pytest.mark.parametrize("dt, cdt", [(0.002, 0.01), (0.01, 0.01)])
def test_fused_costs_at_other_rates(dt, cdt):
    """Five physics steps per control step, and one: the substep loop is the task's."""
    base = gains.load("backstepping", "default")
    kw = dict(physics_timestep_s=dt, control_timestep_s=cdt)
    ref = tuning.Evaluator("backstepping", "altitude", base, fused=False, **kw)
    fused = tuning.Evaluator("backstepping", "altitude", base, **kw)
    X = _candidates(ref, k=2)
    np.testing.assert_allclose(fused.costs(X)[0], ref.costs(X)[0], rtol=REL)
