"""What an agent knows of its teammates: only what the team's radio model delivered.

Each control step every flying drone broadcasts its own measured position and velocity over a
:class:`~mjquad.team.comms.Link` with the scenario's ``[comms]`` latency, loss and timeout (the
same model the formation logic uses, as a channel of its own with its own generator). Agent i
then sees, for every other drone j in index order, :data:`PEER_WIDTH` values:

* ``rel_p_W`` (3): j's last received position minus i's own measured position, m;
* ``v_W`` (3): j's last received velocity, m/s;
* ``age_s`` (1): how old that message is, s (0 with no latency and no loss);
* ``heard`` (1): 1 if j was heard within ``comms.timeout_s``, else 0.

Before the first step every member knows every other's start (the link's pre-flight handshake).
"""

from __future__ import annotations

import numpy as np

from mjquad.team.comms import Link, LinkConfig

PEER_WIDTH = 8
#: Stream key of the agents' radio in the episode's seed sequence (apart from the task's).
RADIO_STREAM = 16


class AgentRadio:
    """The agents' radio for a team of N.

    Args:
        n: Team size.
        config: The scenario's link parameters.
        control_dt_s: Control period, s.
        horizon_s: Longest message age reported, s (the episode length).
    """

    def __init__(self, n: int, config: LinkConfig, control_dt_s: float, horizon_s: float
                 ) -> None:
        self.n = n
        self.config = config
        self.dt = control_dt_s
        self.horizon_s = float(horizon_s)
        self.link: Link | None = None

    def reset(self, seed: int, t_s: float, p_W: np.ndarray, v_W: np.ndarray) -> None:
        """New episode: a fresh link whose losses come from ``seed``; every start is known."""
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(RADIO_STREAM,)))
        self.link = Link(self.n, self.config, self.dt, rng)
        self.link.prime(t_s, p_W, v_W, [None] * self.n)

    def exchange(self, t_s: float, p_W: np.ndarray, v_W: np.ndarray, sending: np.ndarray
                 ) -> None:
        """One control step of traffic: the senders' states at ``t_s`` go out, due ones arrive."""
        none = [None] * self.n
        self.link.broadcast(t_s, p_W, v_W, sending, none)
        self.link.deliver()
        self.link.hear_self(t_s, p_W, v_W, none)

    def peers(self, t_s: float, p_own_W: np.ndarray) -> np.ndarray:
        """Each agent's view of the others, (N, N - 1, PEER_WIDTH), others in index order."""
        link, n = self.link, self.n
        others = np.array([[j for j in range(n) if j != i] for i in range(n)],
                          dtype=int).reshape(n, n - 1)
        rows = np.arange(n)[:, None]
        p = link.p_W[rows, others] - p_own_W[:, None, :]
        v = link.v_W[rows, others]
        age = np.clip(t_s - link.stamp_s[rows, others], 0.0, self.horizon_s)
        heard = link.alive(t_s)[rows, others].astype(float)
        return np.concatenate([p, v, age[..., None], heard[..., None]], axis=2)

    def bounds(self, p_bound_m: float, v_bound_mps: float) -> tuple[np.ndarray, np.ndarray]:
        """Low and high bounds of one peer's values, (PEER_WIDTH,) each."""
        hi = np.array([2 * p_bound_m] * 3 + [v_bound_mps] * 3 + [self.horizon_s, 1.0])
        lo = np.array([-2 * p_bound_m] * 3 + [-v_bound_mps] * 3 + [0.0, 0.0])
        return lo, hi
