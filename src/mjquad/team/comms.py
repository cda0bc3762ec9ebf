"""The team's radio: every member broadcasts its state each control step; receivers get each
message after a latency, or never (packet loss), independently per link. Seeded Generator.

What a drone knows of the others is only what this link delivered: the formation logic reads
``view`` arrays, never the true state, which is what makes the team decentralised.

:class:`Link` keeps the all-to-all (N, N) view: the agents' radio (:mod:`mjquad.envs.radio`)
reads it whole, and it is the reference for :class:`~mjquad.team.radio.Radio`, the O(N) radio
of the guidance layer, which has the same semantics.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LinkConfig:
    """Radio link parameters.

    Attributes:
        latency_s: Delivery delay of every message, s (>= 0).
        loss: Probability that one message on one link is lost, in [0, 1).
        timeout_s: A member unheard for this long is taken as lost, s (> 0).
    """

    latency_s: float = 0.0
    loss: float = 0.0
    timeout_s: float = 0.5

    def __post_init__(self) -> None:
        if not self.latency_s >= 0:
            raise ValueError(f"link latency_s must be >= 0, got {self.latency_s!r}")
        if not 0 <= self.loss < 1:
            raise ValueError(f"link loss must be in [0, 1), got {self.loss!r}")
        if not self.timeout_s > 0:
            raise ValueError(f"link timeout_s must be > 0, got {self.timeout_s!r}")


class Link:
    """All-to-all broadcast among N members.

    Attributes (the receivers' views, row = receiver, column = sender):
        stamp_s: Send time of the newest message received, (N, N); -inf before any.
        p_W, v_W: Sender position and velocity in that message, (N, N, 3).
    A payload object (e.g. the leader's slot table) is kept once per sender and send time, and
    :meth:`payload_of` finds the one a receiver last got; nothing is copied per link, so the
    cost per step is O(N^2) numpy plus O(N) Python.
    """

    def __init__(self, n: int, config: LinkConfig, control_dt_s: float,
                 rng: np.random.Generator) -> None:
        self.n = n
        self.config = config
        self.delay_steps = int(round(config.latency_s / control_dt_s))
        self.rng = rng
        self._queue: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, list]] = []
        self.stamp_s = np.full((n, n), -np.inf)
        self.p_W = np.zeros((n, n, 3))
        self.v_W = np.zeros((n, n, 3))
        self._history: list[dict[float, object]] = [{} for _ in range(n)]
        self._keep = self.delay_steps + int(np.ceil(config.timeout_s / control_dt_s)) + 2
        self._sent = 0  # messages broadcast so far (the handshake is message 0)
        #: Optional loss draws instead of ``rng``: message index -> (N, N) uniforms in [0, 1)
        #: (row receiver), e.g. :func:`mjquad.team.radio.uniform_draws` to compare with Radio.
        self.draws: Callable[[int], np.ndarray] | None = None

    def broadcast(self, t_s: float, p_W: np.ndarray, v_W: np.ndarray, sending: np.ndarray,
                  payloads: list) -> None:
        """Queues this step's messages of every member with ``sending`` true."""
        self._sent += 1
        self._queue.append((t_s, p_W.copy(), v_W.copy(), sending.copy(), list(payloads),
                            self._sent))

    def deliver(self) -> None:
        """Delivers the messages whose latency has elapsed, dropping each link's with p = loss.

        A member always hears itself at once (its own state is not sent over the radio).
        """
        while len(self._queue) > self.delay_steps:
            t, p, v, sending, payloads, index = self._queue.pop(0)
            ok = np.broadcast_to(sending[None, :], (self.n, self.n)).copy()
            if self.config.loss > 0:
                u = self.rng.random((self.n, self.n)) if self.draws is None else self.draws(index)
                ok &= u >= self.config.loss
            np.fill_diagonal(ok, False)
            self.stamp_s[ok] = t
            mask = ok[:, :, None]
            np.copyto(self.p_W, np.broadcast_to(p[None], self.p_W.shape), where=mask)
            np.copyto(self.v_W, np.broadcast_to(v[None], self.v_W.shape), where=mask)
            for si in np.flatnonzero(sending):
                if payloads[si] is not None:
                    self._remember(int(si), t, payloads[si])

    def _remember(self, sender: int, t_s: float, payload: object) -> None:
        h = self._history[sender]
        h[t_s] = payload
        while len(h) > self._keep:  # older messages are past every receiver's timeout
            del h[next(iter(h))]

    def payload_of(self, receiver: int, sender: int) -> object | None:
        """The payload of the newest message ``receiver`` has from ``sender`` (None if none)."""
        return self._history[sender].get(float(self.stamp_s[receiver, sender]))

    def payload_senders(self) -> list[int]:
        """Senders with payloads in the history, ascending."""
        return [j for j, h in enumerate(self._history) if h]

    def prime(self, t_s: float, p_W: np.ndarray, v_W: np.ndarray, payloads: list) -> None:
        """Pre-flight handshake: every member knows every other's start state at ``t_s``."""
        self.stamp_s[:] = t_s
        self.p_W[:] = p_W[None, :, :]
        self.v_W[:] = v_W[None, :, :]
        for k in range(self.n):
            if payloads[k] is not None:
                self._remember(k, t_s, payloads[k])

    def hear_self(self, t_s: float, p_W: np.ndarray, v_W: np.ndarray, payloads: list) -> None:
        """Each member's own entry in its view: its current state, no delay."""
        i = np.arange(self.n)
        self.stamp_s[i, i] = t_s
        self.p_W[i, i] = p_W
        self.v_W[i, i] = v_W
        for k in range(self.n):
            if payloads[k] is not None:
                self._remember(k, t_s, payloads[k])

    def alive(self, t_s: float) -> np.ndarray:
        """(N, N) bool: receiver row believes sender column is alive (heard within timeout)."""
        return (t_s - self.stamp_s) <= self.config.timeout_s + 1e-9
