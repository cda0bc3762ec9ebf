"""The reference radio: the dense (N, N) :class:`~mjquad.team.comms.Link` behind the interface
of the O(N) :class:`~mjquad.team.radio.Radio`, O(N^2) per step.

The guidance layer runs on either (``LeaderFollower(..., radio=DenseRadio)``); tests require the
same references from both, and ``benchmarks/bench_guidance.py`` times both. With loss, its
losses are Radio's counter-based draws (the same key from the same generator), so the two
agree message by message.
"""

from __future__ import annotations

import numpy as np

from mjquad.team import formation as fm
from mjquad.team.comms import Link, LinkConfig
from mjquad.team.radio import uniform_draws


class DenseRadio:
    """:class:`~mjquad.team.radio.Radio`'s interface over the all-to-all view of a Link.

    Args:
        n: Team size.
        config: Latency, loss and timeout.
        control_dt_s: Period of the steps, s.
        rng: The episode's generator (one key is drawn from it when ``loss > 0``).
    """

    def __init__(self, n: int, config: LinkConfig, control_dt_s: float,
                 rng: np.random.Generator) -> None:
        self.n = n
        self.link = Link(n, config, control_dt_s, rng)
        self.lossy = config.loss > 0
        self.common_view = False
        if self.lossy:
            key = int(rng.integers(0, 2**63))
            rows, cols = np.indices((n, n))
            self.link.draws = lambda m: uniform_draws(key, m, cols, rows)
        self.t_s = -np.inf

    def prime(self, t_s: float, p_W: np.ndarray, v_W: np.ndarray,
              payloads: dict[int, object]) -> None:
        """Pre-flight handshake (see :meth:`Radio.prime`)."""
        self.t_s = t_s
        self.link.prime(t_s, p_W, v_W, [payloads.get(i) for i in range(self.n)])

    def exchange(self, t_s: float, p_W: np.ndarray, v_W: np.ndarray, sending: np.ndarray,
                 payloads: dict[int, object]) -> None:
        """One step of traffic (see :meth:`Radio.exchange`)."""
        self.t_s = t_s
        listed = [payloads.get(i) for i in range(self.n)]
        self.link.broadcast(t_s, p_W, v_W, sending, listed)
        self.link.deliver()
        self.link.hear_self(t_s, p_W, v_W, listed)

    def _alive(self) -> np.ndarray:
        return self.link.alive(self.t_s)

    def heard_by_all(self, sender: int) -> bool:
        """Whether every member takes ``sender`` for alive."""
        return bool(self._alive()[:, sender].all())

    def stamps(self, receivers: np.ndarray, senders: np.ndarray) -> np.ndarray:
        """Send times of the newest messages, pairs, s."""
        return self.link.stamp_s[receivers, senders]

    def hears(self, receivers: np.ndarray, senders: np.ndarray) -> np.ndarray:
        """Alive in the receivers' views, pairs, bool."""
        return self._alive()[receivers, senders]

    def alive_row(self, receiver: int) -> np.ndarray:
        """Whom the receiver takes for alive, (N,) bool."""
        return self._alive()[receiver].copy()

    def row(self, receiver: int) -> tuple[np.ndarray, np.ndarray]:
        """(alive (N,), heard positions (N, 3)) in the receiver's view."""
        return self._alive()[receiver].copy(), self.link.p_W[receiver].copy()

    def payload_of(self, receiver: int, sender: int) -> object | None:
        """Payload of the newest message ``receiver`` has from ``sender``."""
        return self.link.payload_of(receiver, sender)

    def payload_senders(self) -> list[int]:
        """Senders with payloads in the history, ascending."""
        return self.link.payload_senders()

    def separation(self, receivers: np.ndarray, radius_m: float, gain_per_s: float
                   ) -> np.ndarray:
        """The separation pushes by the dense reference, (N, 3) m/s."""
        alive = self._alive() & receivers[:, None]
        return fm.separation_push(self.link.p_W, alive, radius_m, gain_per_s)

    def close_pairs(self, receivers: np.ndarray, radius_m: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """All close (receiver, sender) pairs by brute force (see :meth:`Radio.close_pairs`)."""
        n = self.n
        heard = self.link.p_W
        own = heard[np.arange(n), np.arange(n)]
        d_vec = own[:, None, :] - heard
        d2 = np.einsum("ijk,ijk->ij", d_vec, d_vec)
        close = self._alive() & receivers[:, None] & (d2 < radius_m * radius_m) & (d2 > 1e-18)
        i, j = np.nonzero(close)
        return i, j, d_vec[i, j], d2[i, j]
