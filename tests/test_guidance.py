"""The guidance layer at its own rate: same behaviour at the control rate, metrics that converge
as the guidance rate rises, and the validation of the period."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mjquad import sim
from mjquad.io import scenario
from mjquad.io.scenario import ScenarioError

PERIODS_S = (0.01, 0.02, 0.05, 0.1)  # the control period first


def _metrics(period_s: float) -> dict:
    base = scenario.load("free")
    sc = dataclasses.replace(base, duration_s=60.0,
                             physics=dataclasses.replace(base.physics,
                                                         guidance_timestep_s=period_s))
    r = sim.run(sc)
    assert r.status == "completed"
    team = r.metrics["team"]
    return {"formation_rms": team["formation_error_rms_m"],
            "formation_max": team["formation_error_max_m"],
            "separation": team["min_separation_m"],
            "tracking": float(np.mean([d["tracking_error_rms_m"] for d in r.metrics["drones"]]))}


@pytest.mark.slow
def test_metrics_converge_at_first_order_as_the_guidance_rate_rises():
    runs = {p: _metrics(p) for p in PERIODS_S}
    ref = runs[PERIODS_S[0]]
    for name in ref:
        d = [abs(runs[p][name] - ref[name]) for p in PERIODS_S[1:]]
        assert d[0] < d[1] < d[2], (name, d)  # closer to the control-rate run as the rate rises
    # A held reference velocity lags by O(period): the deviation from the control-rate run grows
    # like (period - control period), so the 0.1 s and 0.05 s deviations stand in the ratio
    # (0.1 - 0.01) / (0.05 - 0.01) = 2.25 (allow +-40 % for the higher-order terms).
    for name in ("formation_rms", "tracking"):
        ratio = abs(runs[0.1][name] - ref[name]) / abs(runs[0.05][name] - ref[name])
        assert 0.6 * 2.25 < ratio < 1.4 * 2.25, (name, ratio)


def test_guidance_period_equal_to_the_control_period_changes_nothing():
    base = scenario.load("hover")
    sc = dataclasses.replace(base, duration_s=3.0)
    a = sim.run(sc)
    b = sim.run(dataclasses.replace(sc, physics=dataclasses.replace(
        sc.physics, guidance_timestep_s=sc.physics.control_timestep_s)))
    np.testing.assert_array_equal(a.trajectory.p_W, b.trajectory.p_W)


def test_between_updates_the_reference_moves_at_its_velocity():
    base = scenario.load("free")
    sc = dataclasses.replace(base, duration_s=12.0, physics=dataclasses.replace(
        base.physics, guidance_timestep_s=0.05))
    tr = sim.run(sc).trajectory
    # Sample j holds the reference of the control step that started at t_s[j] - 0.01 s; the
    # guidance updates every 5th control step, and in between each drone's reference moves on
    # at the velocity of that update: equal steps inside a segment, a new step after it.
    step_index = np.round(tr.t_s / sc.physics.control_timestep_s).astype(int) - 1
    k = np.flatnonzero((tr.t_s > 9.0) & (tr.t_s < 11.0))
    segment = step_index[k] // 5
    d = np.diff(tr.p_ref_W[k, :, :2], axis=0)  # (K - 1, N, 2)
    inside = segment[1:] == segment[:-1]
    same = inside[1:] & inside[:-1]  # consecutive differences within one segment
    np.testing.assert_allclose(d[1:][same], d[:-1][same], rtol=0, atol=1e-12)
    across = ~inside[1:] | ~inside[:-1]
    assert np.abs(d[1:][across] - d[:-1][across]).max() > 1e-6  # updates do change it


@pytest.mark.parametrize("period", [0.015, -0.05])
def test_a_period_that_is_not_a_multiple_is_refused(tmp_path, period):
    path = tmp_path / "g.toml"
    path.write_text(f"[physics]\ncontrol_timestep_s = 0.01\nguidance_timestep_s = {period}\n")
    with pytest.raises(ScenarioError, match=r"physics.guidance_timestep_s = "):
        scenario.load(path)
