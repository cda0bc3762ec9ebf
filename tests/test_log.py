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
