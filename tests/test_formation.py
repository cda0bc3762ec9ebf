"""Formation flight: geometry, optimal assignment, reconfiguration, failures, lossy radio."""

import dataclasses

import numpy as np
import pytest

from mjquad import sim
from mjquad.io import scenario
from mjquad.team import formation as fm
from mjquad.team.comms import Link, LinkConfig


@pytest.mark.parametrize("shape,sizes", [("line", [1, 2, 3, 6]), ("column", [2, 5]),
                                         ("wedge", [3, 5, 7]), ("diamond", [4]),
                                         ("box", [4, 6, 9])])
def test_slot_geometry(shape, sizes):
    for n in sizes:
        s = fm.slots(shape, n, 10.0)
        assert s.shape == (n, 3)
        np.testing.assert_array_equal(s[0], 0.0)  # the leader's slot
        if n > 1:
            d = np.linalg.norm(s[:, None] - s[None], axis=-1)[np.triu_indices(n, 1)]
            assert d.min() >= 10.0 - 1e-9  # the separating span
        if shape in ("line", "wedge") and n % 2 == 1:
            assert s[:, 1].mean() == pytest.approx(0.0, abs=1e-12)  # symmetric about the course
        if shape in ("column", "wedge", "diamond", "box"):
            assert np.all(s[1:, 0] <= 1e-12)  # followers never ahead of the leader


def test_slots_rotate_with_the_heading():
    s = fm.slots("column", 3, 10.0)
    r = fm.rotate(s, np.pi / 2)  # flying north: the column trails south
    np.testing.assert_allclose(r[:, :2], [[0, 0], [0, -10], [0, -20]], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), np.linalg.norm(s, axis=1))


@pytest.mark.parametrize("shape,n", [("diamond", 5), ("box", 5), ("box", 7), ("diamond", 3)])
def test_shapes_refuse_sizes_they_cannot_hold(shape, n):
    with pytest.raises(fm.FormationError, match=f"'{shape}'"):
        fm.slots(shape, n, 10.0)
    assert not fm.admits(shape, n)


def test_assignment_is_optimal_against_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(60):
        m = int(rng.integers(1, 6))
        k = m + int(rng.integers(0, 2))
        p, q = rng.uniform(-20, 20, (m, 3)), rng.uniform(-20, 20, (k, 3))
        fast, slow = fm.assign(p, q), fm.assign_brute_force(p, q)
        c_fast = float(((p - q[fast]) ** 2).sum())
        c_slow = float(((p - q[slow]) ** 2).sum())
        assert c_fast == pytest.approx(c_slow, rel=1e-12)
        assert len(set(fast.tolist())) == m


def test_link_latency_and_loss_statistics():
    n, dt = 4, 0.01
    link = Link(n, LinkConfig(latency_s=0.05, loss=0.25), dt, np.random.default_rng(1))
    p = np.arange(12.0).reshape(4, 3)
    received = 0
    for k in range(2000):
        link.broadcast(k * dt, p, p, np.ones(n, bool), [None] * n)
        before = link.stamp_s.copy()
        link.deliver()
        if k == 4:  # five messages queued, none delivered yet (latency = 5 steps)
            assert np.all(np.isinf(link.stamp_s[~np.eye(n, dtype=bool)]))
        if k >= 5:  # the message delivered now was sent five steps ago
            new = link.stamp_s != before
            assert np.allclose(link.stamp_s[new], (k - 5) * dt)
            received += int(new.sum())
    links = n * (n - 1) * (2000 - 5)
    # Binomial(links, 0.75): 5 sigma bound on the delivered fraction.
    assert abs(received / links - 0.75) < 5 * np.sqrt(0.75 * 0.25 / links)


def _run(name, **changes):
    sc = scenario.load(name)
    if changes:
        sc = dataclasses.replace(sc, **changes)
    return sim.run(sc)


def _formation_error(r, t0, t1):
    tr = r.trajectory
    k = (tr.t_s >= t0) & (tr.t_s < t1)
    followers = tr.active[k] & (np.arange(tr.n_drones)[None] != tr.leader[k][:, None])
    err = np.linalg.norm(tr.p_W[k] - tr.slot_W[k], axis=2)
    return float(err[followers].max())


@pytest.mark.slow
def test_free_flight_keeps_the_formation_through_turns():
    r = _run("free")
    t = r.metrics["team"]
    assert r.status == "completed" and t["mission_complete"]
    # 90 degree corners: the frame turns at most 0.8 (v_max - v) / r_slot = 0.17 rad/s and the
    # outer slot lags by at most ~2 m; straight legs hold the slots within 0.1 m.
    assert t["formation_error_max_m"] < 3.0
    assert _formation_error(r, 20, 35) < 0.1
    assert t["min_separation_m"] >= 0.9 * 10.0


@pytest.mark.slow
def test_reconfiguration_is_collision_free_and_settles():
    r = _run("reconfigure")
    sc = scenario.load("reconfigure")
    assert r.status == "completed" and r.metrics["team"]["mission_complete"]
    assert [e.kind for e in r.events].count("reconfigure") == 3
    # Never closer than the limit; in fact the synchronised straight-line transitions of the
    # squared-travel assignment keep at least half the spacing.
    assert r.metrics["team"]["min_separation_m"] >= sc.safety.min_separation_m
    assert r.metrics["team"]["min_separation_m"] >= 0.5 * sc.team.spacing_m
    assert_each_transition_settles(r)


def _transition_end(event) -> float:
    """When the transition a ``slots`` event announces ends, s."""
    return float(event.message.split("until ")[1].split(" s")[0])


def assert_each_transition_settles(r, within_s=5.0, tol_m=0.1):
    """After each slot transition ends, the slots are held within ``tol_m`` ``within_s`` later."""
    slots = [e for e in r.events if e.kind == "slots"]
    assert slots
    for k, e in enumerate(slots):
        end = _transition_end(e)
        nxt = slots[k + 1].t_s if k + 1 < len(slots) else r.trajectory.t_s[-1]
        if end + within_s + 2.0 <= nxt:
            assert _formation_error(r, end + within_s, end + within_s + 2.0) < tol_m, e


@pytest.fixture(scope="module")
def failure_run():
    return _run("failure")


@pytest.mark.slow
def test_follower_failure_is_noticed_and_the_team_reforms(failure_run):
    r = failure_run
    lost = [e for e in r.events if e.kind == "member_lost"]
    # Noticed from the missing heartbeat: within the 0.5 s timeout (+ one control step).
    assert lost and 25.0 < lost[0].t_s <= 25.0 + 0.5 + 0.011
    assert "[3]" in lost[0].message
    # Four members reform: their transition ends and 5 s later the slots are held.
    assert_each_transition_settles(r)
    assert _formation_error(r, 40.0, 45.0) < 0.1


def test_leader_failure_hands_over_and_the_mission_completes(failure_run):
    r = failure_run
    change = [e for e in r.events if e.kind == "leader_change"]
    assert change and 45.0 < change[0].t_s <= 45.0 + 0.5 + 0.011
    assert change[0].drone not in (0, 3)
    assert r.status == "completed" and r.metrics["team"]["mission_complete"]
    assert r.metrics["team"]["min_separation_m"] >= 2.0
    # The three members' transition (its length set by the slots' 0.25 m/s^2 acceleration
    # budget) ends, and from 5 s later to the end of the path the slots are held.
    end = _transition_end(next(e for e in r.events if e.kind == "slots" and e.t_s > 45.0))
    assert end < 80.0 and _formation_error(r, end + 5.0, 90.0) < 0.1
    failed = {d["id"] for d in r.metrics["drones"] if d["failed"]}
    assert failed == {0, 3}


@pytest.mark.slow
def test_latency_and_packet_loss_degrade_but_do_not_break(failure_run):
    lossy = _run("failure", comms=scenario.Comms(latency_s=0.1, loss=0.3))
    assert lossy.status == "completed" and lossy.metrics["team"]["mission_complete"]
    assert lossy.metrics["team"]["min_separation_m"] >= 2.0
    base = failure_run.metrics["team"]["formation_error_rms_m"]
    assert lossy.metrics["team"]["formation_error_rms_m"] < base + 0.5
    lost = [e for e in lossy.events if e.kind == "member_lost"]
    assert lost[0].t_s <= 25.0 + 0.5 + 0.1 + 0.011  # timeout + latency + one step
