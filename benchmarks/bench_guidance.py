"""Guidance-layer benchmark: time per guidance step for N = 1 ... 1000, new radio against the
dense reference, in one run.

The radio column is the default guidance (its common case on the fast path,
:mod:`mjquad.team.fast_path`); "general" is the same with ``fast_path=False``.

Flies the guidance layer alone (radio, leader-follower, formation, avoidance; no physics): a
wedge of N on the ``free`` mission's path, each drone tracking its reference with a first-order
lag (so the team moves, turns and keeps its formation as in a flight), for ``--steps`` guidance
steps after a warm-up, at the 10 ms control period. Times only the reference source's call
(``LeaderFollower.__call__``), the minimum over ``--repeats`` runs, and prints per N: the time
per step and per drone for the O(N) :class:`~mjquad.team.radio.Radio` and for the dense
(N, N) :class:`~mjquad.team.radio_dense.DenseRadio` reference with its brute-force separation,
and their ratio. Both give the same references (checked here on the last step; the tests check
every step).

Usage:
    python benchmarks/bench_guidance.py [--sizes 1 10 100 300 1000] [--steps 300]
        [--repeats 3] [--latency 0.0] [--loss 0.0] [--no-dense]

Measured numbers belong in the README; nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mjquad.state import TeamState
from mjquad.team import formation as fm
from mjquad.team.avoidance import AvoidanceConfig
from mjquad.team.comms import LinkConfig
from mjquad.team.leader_follower import LeaderFollower
from mjquad.team.mission import Mission
from mjquad.team.radio import Radio
from mjquad.team.radio_dense import DenseRadio
from mjquad.team.slots import Plan

DT_S = 0.01
WARMUP_STEPS = 20


def make_source(n: int, radio=Radio, latency_s: float = 0.0, loss: float = 0.0,
                fast_path: bool = True) -> tuple[LeaderFollower, np.ndarray]:
    """A wedge of ``n`` on the ``free`` mission's path, and its start positions (n, 3) m."""
    mission = Mission(start_m=(0.0, 0.0), altitude_m=10.0,
                      waypoints_m=((60.0, 0.0), (60.0, 40.0), (0.0, 40.0)), speed_mps=2.0,
                      depart_s=0.0)
    plan = Plan(shape="wedge", spacing_m=10.0, max_speed_mps=5.0, separation_m=4.0)
    source = LeaderFollower(mission, plan, n, 0, LinkConfig(latency_s, loss, 0.5), DT_S,
                            avoidance=AvoidanceConfig(), radio=radio, fast_path=fast_path)
    p_W = fm.slots("wedge", n, 10.0)
    p_W[:, 2] = 10.0
    return source, p_W


def fly(n: int, steps: int, radio=Radio, latency_s: float = 0.0, loss: float = 0.0,
        fast_path: bool = True) -> tuple[float, np.ndarray]:
    """Seconds spent in the reference source over ``steps`` steps, and the last references."""
    source, p_W = make_source(n, radio, latency_s, loss, fast_path)
    v_W = np.zeros((n, 3))
    q, w = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), np.zeros((n, 3))
    source.reset(np.random.default_rng(0), TeamState(p_W.copy(), q, v_W.copy(), w))
    active = np.ones(n, dtype=bool)
    spent = 0.0
    ref = None
    for k in range(WARMUP_STEPS + steps):
        state = TeamState(p_W.copy(), q, v_W.copy(), w)
        t0 = time.perf_counter()
        ref = source(k * DT_S, state, active)
        if k >= WARMUP_STEPS:
            spent += time.perf_counter() - t0
        p_next = p_W + DT_S * (ref.v_W + 2.0 * (ref.p_W - p_W))
        v_W = (p_next - p_W) / DT_S
        p_W = p_next
    return spent, np.concatenate([ref.p_W, ref.v_W, ref.a_W], axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100, 300, 1000])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--latency", type=float, default=0.0, help="radio latency, s")
    ap.add_argument("--loss", type=float, default=0.0, help="radio loss per message and link")
    ap.add_argument("--no-dense", action="store_true", help="skip the dense reference")
    args = ap.parse_args()
    print(f"guidance step, {args.steps} steps after {WARMUP_STEPS} warm-up, min of "
          f"{args.repeats}, latency {args.latency:g} s, loss {args.loss:g}")
    print(f"{'N':>5} {'radio us/step':>14} {'us/drone':>9} {'general us':>11} "
          f"{'general/fast':>13} {'dense us/step':>14} {'us/drone':>9} {'dense/radio':>12}")
    for n in args.sizes:
        steps = max(20, min(args.steps, args.steps * 100 // max(n, 1)))
        link = (args.latency, args.loss)
        new = min(fly(n, steps, Radio, *link)[0] for _ in range(args.repeats)) / steps
        general = min(fly(n, steps, Radio, *link, fast_path=False)[0]
                      for _ in range(args.repeats)) / steps
        row = (f"{n:>5} {new * 1e6:>14.1f} {new * 1e6 / n:>9.2f} {general * 1e6:>11.1f} "
               f"{general / new:>12.2f}x")
        if not args.no_dense:
            dense = min(fly(n, steps, DenseRadio, *link)[0]
                        for _ in range(args.repeats)) / steps
            same = np.array_equal(fly(n, 5, Radio, *link)[1], fly(n, 5, DenseRadio, *link)[1])
            row += (f" {dense * 1e6:>14.1f} {dense * 1e6 / n:>9.2f} {dense / new:>11.2f}x"
                    + ("" if same else "  (references differ!)"))
        print(row, flush=True)


if __name__ == "__main__":
    main()
