"""The per-step sample logs: every sample kept exactly, across block boundaries."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from mjquad.io.log import ESTIMATES, FieldLog, TrajectoryLog
from mjquad.state import Reference, TeamState


def _samples(n: int, steps: int, seed: int = 0):
    """Random arguments of ``append`` for ``steps`` control steps of ``n`` drones."""
    rng = np.random.default_rng(seed)
    for k in range(steps):
        def r(*shape):
            return rng.standard_normal(shape)
        state = TeamState(r(n, 3), r(n, 4), r(n, 3), r(n, 3))
        ref = Reference(r(n, 3), r(n, 3), r(n, 3), r(n))
        rotors = SimpleNamespace(cmd_rpm=r(n, 4), speed_rpm=r(n, 4))
        extras = {"slot_W": r(n, 3), "leader": k % n, "wind_W": r(n, 3), "drag_W": r(n, 3),
                  **{key: r(n, 3) for key in ESTIMATES}}
        yield (0.01 * k, state, ref, r(n, 4), rotors, r(n, 4), rng.random(n) > 0.5,
               r(n), extras)


@pytest.mark.parametrize("n", [1, 7, 300])
def test_trajectory_log_keeps_every_sample_across_blocks(n):
    log = TrajectoryLog(n)
    steps = 3 * int(np.clip(TrajectoryLog.BLOCK_DRONE_ROWS // n, 64, 1024)) + 5
    rows = list(_samples(n, steps))
    for args in rows:
        log.append(*args)
    tr = log.freeze()
    assert len(log) == steps and tr.p_W.shape == (steps, n, 3)
    np.testing.assert_array_equal(tr.t_s, [a[0] for a in rows])
    np.testing.assert_array_equal(tr.q_WB, np.stack([a[1].q_WB for a in rows]))
    np.testing.assert_array_equal(tr.yaw_ref_rad, np.stack([a[2].yaw_rad for a in rows]))
    np.testing.assert_array_equal(tr.rotor_speed_rpm, np.stack([a[4].speed_rpm for a in rows]))
    np.testing.assert_array_equal(tr.active, np.stack([a[6] for a in rows]))
    np.testing.assert_array_equal(tr.leader, [a[8]["leader"] for a in rows])
    np.testing.assert_array_equal(tr.v_est_W, np.stack([a[8]["v_est_W"] for a in rows]))


def test_appended_arrays_are_copied():
    log = TrajectoryLog(2)
    args = next(_samples(2, 1))
    log.append(*args)
    before = args[1].p_W.copy()
    args[1].p_W[:] = 99.0
    np.testing.assert_array_equal(log.freeze().p_W[0], before)


@pytest.mark.parametrize("n", [3, 200])
def test_field_log_equals_the_full_log_on_its_fields(n):
    fields = ("t_s", "p_W", "q_WB", "w_B", "p_ref_W", "u", "rpy_est_rad")
    full, part = TrajectoryLog(n), FieldLog(n, fields)
    for args in _samples(n, 2 * int(np.clip(16384 // n, 64, 1024)) + 3, seed=1):
        full.append(*args)
        part.append(*args)
    tr, kept = full.freeze(), part.freeze()
    assert set(vars(kept)) == set(fields)
    for f in fields:
        np.testing.assert_array_equal(getattr(kept, f), getattr(tr, f), err_msg=f)


@pytest.mark.parametrize("fields", [(), ("p_W", "speed")])
def test_field_log_rejects_unknown_fields(fields):
    with pytest.raises(ValueError, match="FieldLog fields must be among"):
        FieldLog(2, fields)


def _truthful(args, *, estimates: bool, wind: bool, drag: bool):
    """``append`` arguments whose estimates are the truth's very arrays (perfect sensors)
    and whose wind and drag are left out, where asked."""
    t, state, ref, u, rotors, thrust, active, z, extras = args
    extras = dict(extras)
    if estimates:
        extras.update(p_meas_W=state.p_W, p_est_W=state.p_W, v_est_W=state.v_W)
    for key, keep in (("wind_W", wind), ("drag_W", drag)):
        if not keep:
            del extras[key]
    return t, state, ref, u, rotors, thrust, active, z, extras


def _explicit(args):
    """The same sample with every default written out (fresh arrays, nothing shared)."""
    t, state, ref, u, rotors, thrust, active, z, extras = args
    extras = dict(extras)
    for key, truth in (("p_meas_W", state.p_W), ("p_est_W", state.p_W), ("v_est_W", state.v_W)):
        extras[key] = np.array(extras.get(key, truth))
    for key in ("wind_W", "drag_W"):
        extras[key] = np.array(extras.get(key, np.zeros_like(state.p_W)))
    return t, state, ref, u, rotors, thrust, active, z, extras


def _fields(tr) -> dict:
    return {f: getattr(tr, f) for f in tr.__dataclass_fields__}


@pytest.mark.parametrize("n", [2, 300])
def test_truth_estimates_and_absent_wind_are_shared_not_copied(n):
    """Perfect sensors, still air, no drag: the log keeps the same numbers as a log given
    every field explicitly, and the estimates are the truth's arrays themselves."""
    lazy, full = TrajectoryLog(n), TrajectoryLog(n)
    steps = 2 * int(np.clip(TrajectoryLog.BLOCK_DRONE_ROWS // n, 64, 1024)) + 7
    for args in _samples(n, steps, seed=3):
        sample = _truthful(args, estimates=True, wind=False, drag=False)
        lazy.append(*sample)
        full.append(*_explicit(sample))
    got, want = lazy.freeze(), full.freeze()
    for name, a in _fields(want).items():
        np.testing.assert_array_equal(getattr(got, name), a, err_msg=name)
    assert got.p_est_W is got.p_W and got.p_meas_W is got.p_W and got.v_est_W is got.v_W
    assert not got.p_W.flags.writeable  # shared: no write through one changes the other
    assert not got.wind_W.any() and not got.drag_W.any()


@pytest.mark.parametrize(("switch", "field"), [(0, "p_est_W"), (1, "wind_W"), (70, "v_est_W"),
                                               (64, "drag_W"), (130, "p_meas_W")])
def test_a_field_that_stops_being_its_default_is_stored_from_then_on(switch, field):
    """Up to sample ``switch`` the field has its default (truth or zeros), then its own
    values (an estimator starting, a gust): every row, before and after, is what was given,
    across block boundaries (64 rows a block for 300 drones)."""
    n = 300
    lazy, full = TrajectoryLog(n), TrajectoryLog(n)
    for k, args in enumerate(_samples(n, 200, seed=4)):
        sample = _truthful(args, estimates=True, wind=False, drag=False)
        if k >= switch:
            sample[8][field] = args[8][field]  # a value of its own
        lazy.append(*sample)
        full.append(*_explicit(sample))
    got, want = lazy.freeze(), full.freeze()
    for name, a in _fields(want).items():
        np.testing.assert_array_equal(getattr(got, name), a, err_msg=name)
    assert getattr(got, field) is not got.p_W
