"""The O(N) radio against the dense (N, N) reference, its loss draws, the separation neighbours
at the radius bound, the compiled guidance kernels against their numpy references, and the
leader-follower on either radio."""

from __future__ import annotations

import numpy as np
import pytest

from mjquad.state import TeamState
from mjquad.team import formation as fm
from mjquad.team import kernels
from mjquad.team.avoidance import AvoidanceConfig
from mjquad.team.comms import Link, LinkConfig
from mjquad.team.leader_follower import LeaderFollower
from mjquad.team.mission import Mission
from mjquad.team.radio import BRUTE_FORCE_MAX_N, Radio, uniform_draws
from mjquad.team.radio_dense import DenseRadio
from mjquad.team.slots import Plan

DT = 0.01


def _traffic(rng, n, steps, p_fail=0.02, p_pause=0.05):
    """Random team traffic: positions drifting in a box, members that fail for good or pause,
    payloads now and then. Yields (t, p, v, sending, payloads)."""
    p = rng.uniform(-6.0, 6.0, (n, 3))
    failed = np.zeros(n, dtype=bool)
    for k in range(1, steps + 1):
        p = p + rng.normal(0.0, 0.3, (n, 3))
        v = rng.normal(0.0, 1.0, (n, 3))
        failed |= rng.random(n) < p_fail / 10
        sending = ~failed & (rng.random(n) >= p_pause)
        payloads = {int(i): ("payload", k, int(i)) for i in np.flatnonzero(rng.random(n) < 0.2)}
        yield k * DT, p, v, sending, payloads


def _compare_views(radio: Radio, dense: DenseRadio, n: int) -> None:
    ids = np.arange(n)
    rec, snd = np.repeat(ids, n), np.tile(ids, n)
    alive_d = dense.hears(rec, snd)
    np.testing.assert_array_equal(radio.hears(rec, snd), alive_d)
    st_r, st_d = radio.stamps(rec, snd), dense.stamps(rec, snd)
    np.testing.assert_array_equal(st_r[alive_d], st_d[alive_d])  # past the timeout: -inf
    for i in range(n):
        a_r, p_r = radio.row(i)
        a_d, p_d = dense.row(i)
        np.testing.assert_array_equal(a_r, a_d)
        np.testing.assert_array_equal(radio.alive_row(i), a_d)
        np.testing.assert_array_equal(p_r[a_d], p_d[a_d])
        for j in np.flatnonzero(a_d):
            assert radio.payload_of(i, j) == dense.payload_of(i, j)
        assert radio.heard_by_all(i) == dense.heard_by_all(i)
    receivers = np.random.default_rng(n).random(n) < 0.8
    for r in (1.0, 3.0, 6.0):
        got, want = radio.close_pairs(receivers, r), dense.close_pairs(receivers, r)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
        np.testing.assert_allclose(radio.separation(receivers, r, 0.15),
                                   dense.separation(receivers, r, 0.15), rtol=0, atol=1e-12)


@pytest.mark.parametrize("n,latency_s,loss", [(1, 0.0, 0.0), (4, 0.0, 0.0), (7, 0.03, 0.0),
                                              (BRUTE_FORCE_MAX_N + 6, 0.0, 0.0),
                                              (BRUTE_FORCE_MAX_N + 6, 0.05, 0.0),
                                              (6, 0.02, 0.3), (BRUTE_FORCE_MAX_N + 3, 0.0, 0.5)])
def test_radio_gives_the_dense_reference_view(n, latency_s, loss):
    """Latency, members that stop sending (for good or a while), timeouts, payloads; with loss
    both draw each message's loss on each link from the same counter-based scheme."""
    cfg = LinkConfig(latency_s=latency_s, loss=loss, timeout_s=0.08)
    radio = Radio(n, cfg, DT, np.random.default_rng(5))
    dense = DenseRadio(n, cfg, DT, np.random.default_rng(5))
    rng = np.random.default_rng(n)
    p0, v0 = rng.uniform(-6, 6, (n, 3)), np.zeros((n, 3))
    radio.prime(0.0, p0, v0, {0: "start"})
    dense.prime(0.0, p0, v0, {0: "start"})
    _compare_views(radio, dense, n)
    for t, p, v, sending, payloads in _traffic(rng, n, 60):
        radio.exchange(t, p, v, sending, payloads)
        dense.exchange(t, p, v, sending, payloads)
        _compare_views(radio, dense, n)


def test_loss_draws_are_independent_per_message_and_link_and_seeded():
    """Each message on each link is lost with p = loss, independently: the delivered share is
    binomial, two links' losses and two messages' losses are uncorrelated; the same seed gives
    the same losses, another seed others."""
    n, steps, loss = 5, 2000, 0.3
    cfg = LinkConfig(latency_s=0.0, loss=loss, timeout_s=0.5)

    def fresh(seed):
        radio = Radio(n, cfg, DT, np.random.default_rng(seed))
        radio.prime(0.0, np.zeros((n, 3)), np.zeros((n, 3)), {})
        rec, snd = np.nonzero(~np.eye(n, dtype=bool))
        out = np.zeros((steps, rec.size), dtype=bool)
        for k in range(steps):
            t = (k + 1) * DT
            radio.exchange(t, np.zeros((n, 3)), np.zeros((n, 3)), np.ones(n, bool), {})
            out[k] = radio.stamps(rec, snd) == t
        return out

    got = fresh(3)
    links = got.size
    share = got.mean()
    assert abs(share - (1 - loss)) < 5 * np.sqrt(loss * (1 - loss) / links)
    c = np.corrcoef(got.T.astype(float))
    off = c[~np.eye(len(c), dtype=bool)]
    assert np.abs(off).max() < 5 / np.sqrt(steps)  # links independent
    lag = np.corrcoef(got[1:].ravel(), got[:-1].ravel())[0, 1]
    assert abs(lag) < 5 / np.sqrt(links)  # successive messages independent
    np.testing.assert_array_equal(got, fresh(3))
    assert not np.array_equal(got, fresh(4))
    u = uniform_draws(7, np.arange(10**5), 1, 2)
    assert 0.0 <= u.min() and u.max() < 1.0 and abs(u.mean() - 0.5) < 0.005


def test_lossy_link_kernel_equals_its_numpy_reference():
    n = 7
    cfg = LinkConfig(latency_s=0.02, loss=0.6, timeout_s=0.06)
    radio = Radio(n, cfg, DT, np.random.default_rng(2))
    rng = np.random.default_rng(3)
    radio.prime(0.0, rng.normal(size=(n, 3)), np.zeros((n, 3)), {})
    rec, snd = np.repeat(np.arange(n), n), np.tile(np.arange(n), n)
    for t, p, v, sending, payloads in _traffic(rng, n, 40, p_fail=0.3, p_pause=0.3):
        radio.exchange(t, p, v, sending, payloads)
        got = radio.stamps(rec, snd), radio.row(0)[0]
        want_t, _ = radio.lossy_stamps_reference(rec, snd)
        np.testing.assert_array_equal(got[0], want_t)
        np.testing.assert_array_equal(
            got[1], (t - radio.lossy_stamps_reference(np.zeros(n, int), np.arange(n))[0])
            <= cfg.timeout_s + 1e-9)


def test_dense_link_with_the_same_draws_loses_the_same_messages():
    n = 4
    link = Link(n, LinkConfig(loss=0.4), DT, np.random.default_rng(0))
    rows, cols = np.indices((n, n))
    link.draws = lambda m: uniform_draws(11, m, cols, rows)
    link.prime(0.0, np.zeros((n, 3)), np.zeros((n, 3)), [None] * n)
    for k in range(1, 30):
        link.broadcast(k * DT, np.zeros((n, 3)), np.zeros((n, 3)), np.ones(n, bool), [None] * n)
        link.deliver()
        got = link.stamp_s == k * DT
        want = uniform_draws(11, k, cols, rows) >= 0.4
        np.testing.assert_array_equal(got[~np.eye(n, dtype=bool)], want[~np.eye(n, dtype=bool)])


@pytest.mark.parametrize("latency_s,loss", [(0.0, 0.0), (0.04, 0.0), (0.0, 0.4)])
def test_neighbour_search_is_complete_at_the_radius_bound(latency_s, loss):
    """Pairs just inside the reach (1 - 1e-9 of it) are found by the k-d tree, those just
    outside are not, whatever the latency and loss (the tree's radius covers what a receiver
    may have heard)."""
    rng = np.random.default_rng(2)
    n, r = 60, 2.5
    cfg = LinkConfig(latency_s=latency_s, loss=loss, timeout_s=0.3)
    radio = Radio(n, cfg, DT, np.random.default_rng(1))
    dense = DenseRadio(n, cfg, DT, np.random.default_rng(1))
    base = rng.uniform(0, 40, (n, 3))
    base[:, 2] = 10.0
    radio.prime(0.0, base, np.zeros((n, 3)), {})
    dense.prime(0.0, base, np.zeros((n, 3)), {})
    found_inside = 0
    for k in range(1, 40):
        p = base + rng.normal(0, 0.5, (n, 3)) * k / 10
        for a in range(0, n - 1, 2):  # every pair (a, a + 1) at the bound of the reach
            u = rng.normal(size=3)
            p[a + 1] = p[a] + u / np.linalg.norm(u) * r * (1 - 1e-9 if k % 2 else 1 + 1e-9)
        radio.exchange(k * DT, p, np.zeros((n, 3)), np.ones(n, bool), {})
        dense.exchange(k * DT, p, np.zeros((n, 3)), np.ones(n, bool), {})
        got = radio.close_pairs(np.ones(n, bool), r)
        want = dense.close_pairs(np.ones(n, bool), r)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
        found_inside += len(got[0])
    assert found_inside > n  # the bound pairs are there


def test_separation_from_pairs_and_the_kernels_equal_the_dense_push():
    rng = np.random.default_rng(4)
    for _ in range(40):
        n = int(rng.integers(2, 40))
        heard = rng.uniform(0, 8, (n, n, 3))
        own = rng.uniform(0, 8, (n, 3))
        heard[np.arange(n), np.arange(n)] = own
        alive = rng.random((n, n)) < 0.8
        r, g = float(rng.uniform(1, 5)), 0.15
        want = fm.separation_push(heard, alive, r, g)
        d_vec = own[:, None] - heard
        d2 = np.einsum("ijk,ijk->ij", d_vec, d_vec)
        i, j = np.nonzero(alive & (d2 < r * r) & (d2 > 1e-18))
        np.testing.assert_array_equal(
            fm.separation_from_pairs(n, i, d_vec[i, j], d2[i, j], r, g), want)
        np.testing.assert_allclose(kernels.separation_sum(n, i, d_vec[i, j], d2[i, j], r, g),
                                   want, rtol=0, atol=1e-12)
        ii, jj = np.nonzero(alive & ~np.eye(n, dtype=bool))
        np.testing.assert_allclose(kernels.separation_pairs(n, ii, own, heard[ii, jj], r, g),
                                   want, rtol=0, atol=1e-12)
        # One view for every receiver (no loss): the brute-force kernel.
        common = heard[0].copy()
        shared = np.broadcast_to(common, (n, n, 3)).copy()
        shared[np.arange(n), np.arange(n)] = own
        senders, receivers = rng.random(n) < 0.8, rng.random(n) < 0.8
        mask = receivers[:, None] & (senders[None, :] | np.eye(n, dtype=bool))
        np.testing.assert_allclose(
            kernels.separation_brute(own, common, receivers, senders, r, g),
            fm.separation_push(shared, mask, r, g), rtol=0, atol=1e-12)


def test_carrot_and_follower_kernels_equal_their_references():
    rng = np.random.default_rng(9)
    for _ in range(50):
        n = int(rng.integers(1, 30))
        v_ff, aim, v_sep = (rng.normal(0, 3, (n, 3)) for _ in range(3))
        carrot = rng.normal(0, 3, (n, 3))
        active = rng.random(n) < 0.8
        c1, c2 = carrot.copy(), carrot.copy()
        got = kernels.move_carrots(v_ff, aim, c1, v_sep, active, 1.0, 5.0, 0.01)
        want = kernels.move_carrots_reference(v_ff, aim, c2, v_sep, active, 1.0, 5.0, 0.01)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c1, c2, rtol=0, atol=1e-12)
        ws = np.flatnonzero(rng.random(n) < 0.7)
        rel = rng.normal(0, 5, (3, ws.size, 3))
        off = rng.normal(0, 5, (n, 3))
        h, w, a = float(rng.uniform(-4, 4)), float(rng.normal(0, 0.3)), float(rng.normal())
        ref_p, ref_v, ref_a = (rng.normal(0, 2, 3) for _ in range(3))
        outs = [[np.zeros((n, 3)) for _ in range(3)] for _ in range(2)]
        kernels.follower_refs(ws, kernels.rotate_stacked(rel.reshape(-1, 3), h), w, a, ref_p,
                              ref_v, ref_a, 0.07, 10.0, off, *outs[0])
        kernels.follower_refs_reference(ws, rel, h, w, a, ref_p, ref_v, ref_a, 0.07, 10.0, off,
                                        *outs[1])
        for g, want in zip(*outs, strict=True):
            np.testing.assert_allclose(g, want, rtol=0, atol=1e-12)


def _fly(n, steps, radio, latency_s=0.0, loss=0.0, failures=(), hits_every=0, shape="wedge",
         schedule=(), fast_path=True, probe=None):
    mission = Mission(start_m=(0.0, 0.0), altitude_m=10.0,
                      waypoints_m=((40.0, 0.0), (40.0, 30.0)), speed_mps=2.0, depart_s=0.5)
    plan = Plan(shape=shape, spacing_m=10.0, schedule=schedule, separation_m=4.0)
    source = LeaderFollower(mission, plan, n, 0, LinkConfig(latency_s, loss, 0.3), DT,
                            avoidance=AvoidanceConfig(), radio=radio, fast_path=fast_path)
    p = fm.slots(shape, n, 10.0)
    p[:, 2] = 0.1
    v = np.zeros((n, 3))
    q, w = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), np.zeros((n, 3))
    source.reset(np.random.default_rng(0), TeamState(p.copy(), q, v.copy(), w))
    active = np.ones(n, dtype=bool)
    rng = np.random.default_rng(1)
    out = []
    for k in range(steps):
        t = k * DT
        for j, at in failures:
            if k == round(at / DT):
                active[j] = False
        if hits_every and k % hits_every == 0:
            source.sense([rng.normal(0, 3, (int(rng.integers(0, 3)), 3)) + [25.0, 3.0, 10.0]
                          for _ in range(n)])
        ref = source(t, TeamState(p.copy(), q, v.copy(), w), active.copy())
        out.append(np.concatenate([ref.p_W, ref.v_W, ref.a_W, source.slot_W,
                                   ref.yaw_rad[:, None]], axis=1))
        if probe is not None:
            probe(source)
        p_next = p + DT * (ref.v_W + 2.0 * (ref.p_W - p))
        v = (p_next - p) / DT
        p = np.where(active[:, None], p_next, p)
    return np.array(out), [(e.t_s, e.kind, e.drone, e.message) for e in source.events]


@pytest.mark.parametrize("case", [
    dict(n=1, steps=150),
    dict(n=3, steps=900, hits_every=5),
    dict(n=5, steps=900, failures=((3, 2.0), (0, 5.0)), schedule=((1.5, "line"),)),
    dict(n=8, steps=700, latency_s=0.05, failures=((2, 1.0), (0, 3.0))),
    dict(n=8, steps=500, latency_s=0.02, loss=0.3, failures=((0, 2.0),)),
    dict(n=6, steps=600, failures=((0, 1.0),), hits_every=5),  # hits, the leader lost
    dict(n=BRUTE_FORCE_MAX_N + 6, steps=300, failures=((0, 1.0),), schedule=((0.5, "column"),)),
])
def test_leader_follower_flies_the_same_on_the_radio_and_its_dense_reference(case):
    """Succession, re-planning, latency, loss, hits: the same references, slots and events."""
    got, events = _fly(radio=Radio, **case)
    want, events_ref = _fly(radio=DenseRadio, **case)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert events == events_ref
    assert len(events) >= (case["n"] > 1)  # the cases do reconfigure or lose members


def test_a_lossy_team_flies_the_same_for_the_same_seed():
    a, events_a = _fly(6, 300, Radio, latency_s=0.02, loss=0.4, failures=((0, 1.0),))
    b, events_b = _fly(6, 300, Radio, latency_s=0.02, loss=0.4, failures=((0, 1.0),))
    np.testing.assert_array_equal(a, b)
    assert events_a == events_b


_CASES_FAST = [
    dict(n=1, steps=700),
    dict(n=3, steps=900, hits_every=5),
    dict(n=5, steps=900, failures=((3, 2.0), (0, 5.0)), schedule=((1.5, "line"),)),
    dict(n=8, steps=900, latency_s=0.05, failures=((2, 1.0), (0, 3.0))),
    dict(n=8, steps=400, latency_s=0.02, loss=0.3),
    dict(n=6, steps=600, failures=((0, 1.0),), hits_every=5),
    dict(n=BRUTE_FORCE_MAX_N + 16, steps=900, failures=((0, 4.0),),
         schedule=((0.5, "column"),)),
    dict(n=60, steps=1200, latency_s=0.03, shape="box"),
]


@pytest.mark.parametrize("case", _CASES_FAST)
def test_the_fast_common_step_gives_the_general_steps_numbers(case):
    """Fast path on and off: the same references, yaw, ideal slots, events, detours and
    leader messages, to the last bit, and the fast path does take most steps."""
    seen: list = []

    def probe(source, log):
        msg = source.messages.get(source.team_leader)
        log.append((source.heading, source.turn_rate, source.turn_accel, source.course,
                    source.mission.s, source.team_leader,
                    None if msg is None else (msg.t_s, msg.heading_rad, *msg.ref_p_W,
                                              *msg.ref_v_W, *msg.ref_a_W)))
        telemetry = source.telemetry()
        log.append((*telemetry["slot_W"].ravel(), int(telemetry["leader"])))

    used = []
    got, events = _fly(radio=Radio, probe=lambda s: probe(s, seen) or used.append(s.fast_steps),
                       **case)
    ref_log: list = []
    want, events_ref = _fly(radio=Radio, fast_path=False, probe=lambda s: probe(s, ref_log),
                            **case)
    np.testing.assert_array_equal(got, want)
    assert events == events_ref
    assert seen == ref_log
    used = used[-1]
    if case.get("loss", 0.0) > 0:
        assert used == 0  # a lossy radio has no common view: the general step only
    else:  # (after a failure, the general step only)
        assert used > (0.5 * case["steps"] if not case.get("failures") else 20)


def test_the_fast_step_kernels_equal_their_references():
    """exchange_loss_free == Radio's numpy exchange; separation_grid == separation_brute (to
    the bit); team_step == team_step_reference (1e-12), on random states."""
    from mjquad.team import step_kernels as sk

    rng = np.random.default_rng(7)
    for n, delay in ((1, 0), (7, 0), (9, 3), (40, 1)):
        cfg = LinkConfig(latency_s=delay * DT, timeout_s=0.05)
        radios = [Radio(n, cfg, DT, np.random.default_rng(0)) for _ in range(2)]
        radios[1].compiled = False
        p0 = rng.normal(0, 5, (n, 3))
        for r in radios:
            r.prime(0.0, p0, np.zeros((n, 3)), {})
        for k in range(1, 40):
            p, v = rng.normal(0, 5, (n, 3)), rng.normal(0, 1, (n, 3))
            sending = rng.random(n) > 0.2
            for r in radios:
                r.exchange(k * DT, p, v, sending, {0: k} if k % 3 else {})
            a, b = radios
            for name in ("stamp_s", "p_W", "v_W", "own_p_W", "own_v_W", "_ring_t", "_ring_p",
                         "_ring_v", "_ring_send"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
            np.testing.assert_array_equal(a.sender_alive(), b.sender_alive())
            assert a.all_sending == bool(sending.all())
            assert a.all_alive == bool(b.sender_alive().all())
            assert a.payload_senders() == b.payload_senders()
            assert [a.payload_of(1, j) for j in range(n)] == [b.payload_of(1, j) for j in range(n)]
    for n in (2, 5, 30, 200):
        for spread in (3.0, 30.0):
            own = rng.normal(0, spread, (n, 3))
            heard = own + rng.normal(0, 0.5, (n, 3))
            heard[rng.random(n) < 0.1, :2] = own[0, :2]  # some on a cell border / coincident
            rec, alive = rng.random(n) > 0.1, rng.random(n) > 0.1
            for r in (0.7, 4.0):
                np.testing.assert_array_equal(
                    sk.separation_grid(own, heard, rec, alive, r, 0.15),
                    kernels.separation_brute(own, heard, rec, alive, r, 0.15))
        bad = own.copy()
        bad[0, 0] = np.nan
        bad[1, 1] = 1e300
        np.testing.assert_array_equal(
            sk.separation_grid(bad, heard, rec, alive, 4.0, 0.15),
            kernels.separation_brute(bad, heard, rec, alive, 4.0, 0.15))
    for n, leader in ((1, 0), (4, 0), (6, 2), (30, 29)):
        for grid in (False, True):
            k = n - 1
            args = (leader, rng.normal(0, 5, 3), rng.normal(0, 2, 3), rng.normal(0, 5, (3 * k, 3)),
                    0.2, -0.05, rng.normal(0, 5, 3), rng.normal(0, 2, 3), rng.normal(0, 1, 3),
                    0.03, 10.0, rng.normal(0, 5, (n, 3)), rng.normal(0, 3, (n, 3)),
                    rng.normal(0, 3, (n, 3)), rng.random(n) > 0.1, 4.0, 0.15, grid,
                    rng.normal(0, 5, (n, 3)), np.ones(n, dtype=bool), 1.0, 5.0, DT,
                    rng.normal(0, 5, (n, 3)), rng.normal(0, 5, (k, 3)),
                    rng.normal(0, 1, (n, 3)), 0.4)
            c1, c2 = args[18].copy(), args[18].copy()
            out, yaw = np.full((5, n, 3), np.nan), np.full(n, np.nan)
            sk.team_step(*args[:18], c1, *args[19:], out, yaw)
            got = (*out, yaw)
            want = sk.team_step_reference(*args[:18], c2, *args[19:])
            for g, w_ in zip(got, want, strict=True):
                np.testing.assert_allclose(g, w_, rtol=0, atol=1e-12)
            np.testing.assert_allclose(c1, c2, rtol=0, atol=1e-12)
