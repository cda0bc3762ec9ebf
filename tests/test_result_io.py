"""A Result is plain data: it saves to one file, loads back, pickles, and its metrics and
recording are functions of it alone."""

from __future__ import annotations

import dataclasses
import json
import pickle

import numpy as np
import pytest

from mjquad import sim
from mjquad.io import metrics, result, scenario
from mjquad.io.recording import write_rrd


@pytest.fixture(scope="module")
def gust_run():
    """25 s of the wind scenario (gusts at 10 s and 20 s), with sensed points and a detour
    record added so that every field of the Result holds data."""
    sc = dataclasses.replace(scenario.load("wind"), duration_s=25.0)
    r = sim.run(sc)
    sensed = ((1.0, np.array([[1.0, 2.0, 3.0]])), (2.0, np.array([[4.0, 5.0, 6.0],
                                                                  [7.0, 8.0, 9.5]])))
    detour = {"t_s": 3.0, "center_m": [1.0, 2.0], "radius_m": 4.0, "side": 1.0,
              "theta_start": 0.0, "theta_end": 3.14, "direction": [1.0, 0.0]}
    return metrics.attach(dataclasses.replace(r, sensed=sensed, detours=(detour,)))


def _doc(m: dict) -> dict:
    return json.loads(json.dumps(metrics.clean(m)))


def _assert_same(a: result.Result, b: result.Result) -> None:
    for f in dataclasses.fields(result.Trajectory):
        x, y = getattr(a.trajectory, f.name), getattr(b.trajectory, f.name)
        assert x.dtype == y.dtype and x.shape == y.shape, f.name
        np.testing.assert_array_equal(x, y, err_msg=f.name)
    np.testing.assert_array_equal(a.initial_p_W, b.initial_p_W)
    assert len(a.sensed) == len(b.sensed)
    for (ta, pa), (tb, pb) in zip(a.sensed, b.sensed, strict=True):
        assert ta == tb
        np.testing.assert_array_equal(pa, pb)
    skip = {"trajectory", "initial_p_W", "sensed", "metrics"}
    for f in dataclasses.fields(result.Result):
        if f.name not in skip:
            assert getattr(a, f.name) == getattr(b, f.name), f.name
    assert _doc(a.metrics) == _doc(b.metrics)


def test_the_run_has_gust_windows_and_metrics(gust_run):
    assert gust_run.gust_windows == ((10.0, 12.0, 1.0), (20.0, 22.0, -1.0))
    assert gust_run.metrics["drones"][0]["gusts"]["per_gust"]


def test_save_and_load_give_the_same_result(gust_run, tmp_path):
    path = result.save(gust_run, tmp_path / "run.npz")
    _assert_same(gust_run, result.load(path))


def test_a_loaded_run_is_measured_again_to_the_same_metrics(gust_run, tmp_path):
    loaded = result.load(result.save(gust_run, tmp_path / "run"))
    assert _doc(metrics.compute(loaded)) == _doc(metrics.compute(gust_run))
    assert _doc(metrics.compute(gust_run)) == _doc(gust_run.metrics)


def test_a_result_pickles(gust_run):
    back = pickle.loads(pickle.dumps(gust_run))
    _assert_same(gust_run, back)
    assert _doc(metrics.compute(back)) == _doc(gust_run.metrics)


def test_a_loaded_run_records(gust_run, tmp_path):
    out = write_rrd(result.load(result.save(gust_run, tmp_path / "run")), tmp_path / "run.rrd")
    assert out.stat().st_size > 0


def test_loading_something_else_names_the_file(tmp_path):
    bad = tmp_path / "not_a_result.npz"
    bad.write_bytes(b"hello")
    with pytest.raises(ValueError, match="not_a_result.npz: not a saved mjquad result"):
        result.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ValueError, match="other.npz: not a saved mjquad result"):
        result.load(other)
