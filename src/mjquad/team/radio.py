"""The team's radio, linear in N: per-sender message histories instead of an all-to-all view.

Semantics (the same as :class:`~mjquad.team.comms.Link`, the dense (N, N) reference):

* every member broadcasts its state (and an optional payload) each guidance step, while it is
  ``sending`` (running);
* the message sent at step k reaches the others at step k + ``delay_steps`` (latency rounded to
  whole steps), or never: **each message on each link is lost independently with p = loss**;
* a receiver's view of a sender is the newest message it has received from it; its view of
  itself is its own current state, at once (it is not sent over the radio);
* a receiver takes a sender for alive while that newest message is at most ``timeout_s`` old;
* before the first step every member knows every other's start (the pre-flight handshake,
  never lost).

How it is stored. Without loss every receiver has received the same messages, so the view is
one row per sender (the newest delivered message: stamp, position, velocity) plus each
member's own state: O(N) per step. With loss the links differ; rather than an (N, N) state,
the radio keeps each sender's last ``window`` messages (enough to cover latency + timeout) and
finds a link's newest message when asked, going back from the newest delivered one until one
was not lost on that link. Whether message k of sender j is lost on the link to receiver i is a
counter-based draw, a hash of (the episode's key, k, j, i) compared with ``loss``: the same seed
gives the same losses, whatever is asked and in what order. A link whose every message in the
window was lost is past its timeout, and its stamp reads -inf (the dense reference keeps the
stale message; no guidance decision reads a link past its timeout).

Payloads (e.g. the leader's slot table, ray hits) are kept once per sender and send time, and
:meth:`Radio.payload_of` finds the one a receiver last got, as in the reference.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from mjquad.team import kernels, step_kernels
from mjquad.team.comms import LinkConfig

#: Team size up to which the separation neighbours are found by brute force (a bounded cost);
#: above it, from a k-d tree.
BRUTE_FORCE_MAX_N = 24
_SLACK = 1e-9  # relative widening of the tree's search radius (its rounding differs)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on uint64 arrays (wrapping arithmetic)."""
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


def uniform_draws(key: int, message: np.ndarray, sender: np.ndarray,
                  receiver: np.ndarray) -> np.ndarray:
    """Counter-based uniform draws in [0, 1), one per (message index, sender, receiver).

    Args:
        key: The episode's key (from its seeded generator).
        message, sender, receiver: Integer arrays of one shape (or broadcastable).
    """
    with np.errstate(over="ignore"):
        x = _mix(np.uint64(key) + np.asarray(message, np.uint64) * _GOLDEN)
        x = _mix(x ^ np.asarray(sender, np.uint64))
        x = _mix(x ^ (np.asarray(receiver, np.uint64) * _GOLDEN))
    return (x >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


class Radio:
    """All-to-all broadcast among N members, O(N) per step (see the module docstring).

    Args:
        n: Team size.
        config: Latency, loss and timeout.
        control_dt_s: Period of the steps (the guidance period), s.
        rng: The episode's generator; one key is drawn from it when ``loss > 0``.
    """

    def __init__(self, n: int, config: LinkConfig, control_dt_s: float,
                 rng: np.random.Generator) -> None:
        self.n = n
        self.config = config
        self.delay_steps = int(round(config.latency_s / control_dt_s))
        timeout_steps = int(np.ceil(config.timeout_s / control_dt_s))
        self._keep = self.delay_steps + timeout_steps + 2  # payloads per sender, as Link
        self.lossy = config.loss > 0
        #: Every receiver has heard the same (no loss): one stamp per sender.
        self.common_view = not self.lossy
        self._key = int(rng.integers(0, 2**63)) if self.lossy else 0
        #: Messages kept per sender: the delay line, or (lossy) every one a link may still use.
        self.window = self.delay_steps + timeout_steps + 3 if self.lossy else self.delay_steps + 1
        self._alive_by = config.timeout_s + 1e-9
        k = self.window
        self._ring_t = np.full(k, -np.inf)
        self._ring_p = np.zeros((k, n, 3))
        self._ring_v = np.zeros((k, n, 3))
        self._ring_send = np.zeros((k, n), dtype=bool)
        self._calls = -1  # index of the newest message (0: the handshake)
        self.t_s = -np.inf
        self.own_p_W = np.zeros((n, 3))
        self.own_v_W = np.zeros((n, 3))
        # The loss-free common view: each sender's newest delivered message.
        self.stamp_s = np.full(n, -np.inf)
        self.p_W = np.zeros((n, 3))
        self.v_W = np.zeros((n, 3))
        self._alive_s: np.ndarray | None = None
        self._history: dict[int, dict[float, object]] = {}
        #: Whether the loss-free exchange runs compiled (False: the numpy reference).
        self.compiled = True
        self.all_sending = self.all_alive = False
        self._alive_buf = np.zeros(n, dtype=bool)

    # ----------------------------------------------------------------------------- traffic

    def prime(self, t_s: float, p_W: np.ndarray, v_W: np.ndarray,
              payloads: dict[int, object]) -> None:
        """Pre-flight handshake: every member knows every other's start state at ``t_s``."""
        self._calls = 0
        self._push(t_s, p_W, v_W, np.ones(self.n, dtype=bool))
        self.stamp_s[:] = t_s
        self.p_W[:] = p_W
        self.v_W[:] = v_W
        self._hear_self(t_s, p_W, v_W, payloads)

    def exchange(self, t_s: float, p_W: np.ndarray, v_W: np.ndarray, sending: np.ndarray,
                 payloads: dict[int, object]) -> None:
        """One step of traffic: the senders' states (and ``payloads``, by sender) go out at
        ``t_s``, the messages whose latency has elapsed arrive, each member hears itself.

        Loss-free, one compiled call (:func:`~mjquad.team.step_kernels.exchange_loss_free`;
        :meth:`_exchange_numpy` is its reference); it also sets :attr:`all_sending` and
        :attr:`all_alive` (every member sends; every sender is heard by all)."""
        self._calls += 1
        if not self.lossy and self.compiled:
            self.all_sending, self.all_alive = step_kernels.exchange_loss_free(
                self._calls, self.delay_steps, self.window, self._ring_t, self._ring_p,
                self._ring_v, self._ring_send, t_s, p_W, v_W, sending, self.stamp_s, self.p_W,
                self.v_W, self.own_p_W, self.own_v_W, self._alive_by, self._alive_buf)
            self.t_s = t_s
            self._alive_s = self._alive_buf  # (overwritten by the next exchange)
            for k, payload in payloads.items():
                if payload is not None:
                    self._remember(k, t_s, payload)
            return
        self.all_sending = self.all_alive = False
        self._exchange_numpy(t_s, p_W, v_W, sending, payloads)

    def _exchange_numpy(self, t_s: float, p_W: np.ndarray, v_W: np.ndarray,
                        sending: np.ndarray, payloads: dict[int, object]) -> None:
        """:meth:`exchange` in numpy (the reference; the lossy radio's only path)."""
        if self.window == 1:  # no latency, no loss: what is sent is heard at once
            if sending.all():
                self.stamp_s[:] = t_s
                np.copyto(self.p_W, p_W)
                np.copyto(self.v_W, v_W)
            else:
                self.stamp_s[sending] = t_s
                self.p_W[sending] = p_W[sending]
                self.v_W[sending] = v_W[sending]
            self._hear_self(t_s, p_W, v_W, payloads)
            return
        self._push(t_s, p_W, v_W, sending)
        due = self._calls - self.delay_steps
        if due >= 1:
            k = due % self.window
            # (Its payloads were kept when it was sent: a receiver finds them by its stamp.)
            if not self.lossy:
                t_due, send = float(self._ring_t[k]), self._ring_send[k]
                if send.all():
                    self.stamp_s[:] = t_due
                    np.copyto(self.p_W, self._ring_p[k])
                    np.copyto(self.v_W, self._ring_v[k])
                else:
                    self.stamp_s[send] = t_due
                    self.p_W[send] = self._ring_p[k][send]
                    self.v_W[send] = self._ring_v[k][send]
        self._hear_self(t_s, p_W, v_W, payloads)

    def _push(self, t_s: float, p_W: np.ndarray, v_W: np.ndarray, sending: np.ndarray) -> None:
        k = self._calls % self.window
        self._ring_t[k] = t_s
        np.copyto(self._ring_p[k], p_W)
        np.copyto(self._ring_v[k], v_W)
        np.copyto(self._ring_send[k], sending)

    def _hear_self(self, t_s: float, p_W: np.ndarray, v_W: np.ndarray,
                   payloads: dict[int, object]) -> None:
        self.t_s = t_s
        np.copyto(self.own_p_W, p_W)
        np.copyto(self.own_v_W, v_W)
        self._alive_s = None
        for k, payload in payloads.items():
            if payload is not None:
                self._remember(k, t_s, payload)

    def _remember(self, sender: int, t_s: float, payload: object) -> None:
        h = self._history.setdefault(sender, {})
        h[t_s] = payload
        while len(h) > self._keep:  # older messages are past every receiver's timeout
            del h[next(iter(h))]

    # ----------------------------------------------------------------------------- views

    def sender_alive(self) -> np.ndarray:
        """Loss-free: (N,) bool, sender j's newest delivered message is within the timeout
        (every receiver other than j agrees)."""
        if self._alive_s is None:
            self._alive_s = (self.t_s - self.stamp_s) <= self._alive_by
        return self._alive_s

    def heard_by_all(self, sender: int) -> bool:
        """Whether every member takes ``sender`` for alive."""
        if self.lossy:
            return bool(self.hears(np.arange(self.n), np.full(self.n, sender)).all())
        return bool(self.sender_alive()[sender])

    def stamps(self, receivers: np.ndarray, senders: np.ndarray) -> np.ndarray:
        """Send time of the newest message each receiver has from each sender, s (pairs)."""
        receivers, senders = np.asarray(receivers), np.asarray(senders)
        if self.lossy:
            return self._lossy_stamps(receivers, senders)[0]
        out = self.stamp_s[senders]
        out[receivers == senders] = self.t_s
        return out

    def hears(self, receivers: np.ndarray, senders: np.ndarray) -> np.ndarray:
        """Whether each receiver takes each sender for alive (pairs, bool)."""
        receivers, senders = np.asarray(receivers), np.asarray(senders)
        if self.lossy:
            return (self.t_s - self.stamps(receivers, senders)) <= self._alive_by
        return self.sender_alive()[senders] | (receivers == senders)

    def alive_row(self, receiver: int) -> np.ndarray:
        """Whom the receiver takes for alive, (N,) bool."""
        i = int(receiver)
        if self.lossy:
            return self.hears(np.full(self.n, i), np.arange(self.n))
        alive = self.sender_alive().copy()
        alive[i] = True
        return alive

    def row(self, receiver: int) -> tuple[np.ndarray, np.ndarray]:
        """Receiver's view of everyone: (alive (N,) bool, heard positions (N, 3) m)."""
        i = int(receiver)
        if self.lossy:
            everyone = np.arange(self.n)
            t, slot = self._lossy_stamps(np.full(self.n, i), everyone)
            p = np.zeros((self.n, 3))
            known = slot >= 0
            p[known] = self._ring_p[slot[known], everyone[known]]
            p[i] = self.own_p_W[i]
            return (self.t_s - t) <= self._alive_by, p
        alive = self.sender_alive().copy()
        alive[i] = True
        p = self.p_W.copy()
        p[i] = self.own_p_W[i]
        return alive, p

    def payload_of(self, receiver: int, sender: int) -> object | None:
        """The payload of the newest message ``receiver`` has from ``sender`` (None if none)."""
        h = self._history.get(int(sender))
        if not h:
            return None
        if receiver == sender:
            return h.get(self.t_s)
        if self.lossy:
            stamp = float(self.stamps(np.array([receiver]), np.array([sender]))[0])
        else:
            stamp = float(self.stamp_s[sender])
        return h.get(stamp)

    def payload_senders(self) -> list[int]:
        """Senders whose payloads may still be heard, ascending: those with one sent within
        the timeout (no older one matches the stamp of a link still alive)."""
        t, by = self.t_s, self._alive_by
        return sorted(j for j, h in self._history.items() if h and t - next(reversed(h)) <= by)

    def payloads_pending(self, besides: int) -> bool:
        """Whether a sender other than ``besides`` is in :meth:`payload_senders`."""
        t, by = self.t_s, self._alive_by
        return any(j != besides and h and t - next(reversed(h)) <= by
                   for j, h in self._history.items())

    def _lossy_stamps(self, receivers: np.ndarray, senders: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """(stamps, ring slot or -1) of each link's newest message not lost on it
        (:func:`~mjquad.team.kernels.lossy_stamps`)."""
        return kernels.lossy_stamps(receivers.astype(np.int64), senders.astype(np.int64),
                                    self._calls, self.delay_steps, self.window,
                                    np.uint64(self._key), self.config.loss, self._ring_t,
                                    self._ring_send, self.t_s)

    def lossy_stamps_reference(self, receivers: np.ndarray, senders: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray]:
        """numpy reference of :meth:`_lossy_stamps`."""
        m = receivers.shape[0]
        t = np.full(m, -np.inf)
        slot = np.full(m, -1)
        own = receivers == senders
        t[own] = self.t_s
        pending = np.flatnonzero(~own)
        # Delivered messages still in the window, newest first; the handshake (message 0)
        # was heard by everyone at once.
        oldest = max(self._calls - self.window + 1, 0)
        messages = [k for k in range(self._calls - self.delay_steps, oldest - 1, -1) if k > 0]
        for msg in messages + ([0] if oldest == 0 else []):
            if pending.size == 0:
                break
            k = msg % self.window
            s, r = senders[pending], receivers[pending]
            ok = self._ring_send[k, s]
            if msg > 0:  # the handshake is never lost
                ok &= uniform_draws(self._key, msg, s, r) >= self.config.loss
            got = pending[ok]
            t[got] = self._ring_t[k]
            slot[got] = k
            pending = pending[~ok]
        return t, slot

    # ----------------------------------------------------------------------------- neighbours

    def separation(self, receivers: np.ndarray, radius_m: float, gain_per_s: float
                   ) -> np.ndarray:
        """Reynolds separation of each receiver from the alive senders it heard inside
        ``radius_m`` (:func:`~mjquad.team.formation.separation_push` on this radio's view),
        (N, 3) m/s; the neighbours as in :meth:`close_pairs`, the sum compiled."""
        if not self.lossy and self.n <= BRUTE_FORCE_MAX_N:
            return kernels.separation_brute(self.own_p_W, self.p_W, receivers,
                                            self.sender_alive(), radius_m, gain_per_s)
        i, j = self._candidates(receivers, radius_m)
        if self.lossy:
            t, slot = self._lossy_stamps(i, j)
            keep = (self.t_s - t) <= self._alive_by
            i, heard = i[keep], self._ring_p[slot[keep], j[keep]]
        else:
            heard = self.p_W[j]
        return kernels.separation_pairs(self.n, i, self.own_p_W, heard, radius_m, gain_per_s)

    def close_pairs(self, receivers: np.ndarray, radius_m: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every (receiver, alive sender) pair closer than ``radius_m`` in the receiver's view.

        Receivers are the members with ``receivers`` true, at their own positions; senders at
        the positions the receiver last heard. The neighbours come from brute force for a small
        team, else a k-d tree over the senders' positions searched with ``radius_m`` plus the
        largest distance between a sender's position in any message a link may still hold and
        the one in the tree (zero without loss, where every receiver heard the same), so by the
        triangle inequality no pair closer than ``radius_m`` is missed.

        Returns:
            (i, j, d_vec (M, 3) = own_i - heard_ij in m, d2 (M,) in m^2), sorted by (i, j),
            with 0 < d2 < radius_m^2 and i != j.
        """
        r2 = radius_m * radius_m
        i, j = self._candidates(receivers, radius_m)
        if self.lossy:
            t, slot = self._lossy_stamps(i, j)
            keep = (self.t_s - t) <= self._alive_by
            i, j, slot = i[keep], j[keep], slot[keep]
            heard = self._ring_p[slot, j]
        else:
            heard = self.p_W[j]
        d_vec = self.own_p_W[i] - heard
        d2 = np.einsum("ij,ij->i", d_vec, d_vec)
        close = (d2 < r2) & (d2 > 1e-18)
        if not close.all():
            i, j, d_vec, d2 = i[close], j[close], d_vec[close], d2[close]
        return i, j, d_vec, d2

    def _candidates(self, receivers: np.ndarray, radius_m: float
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Candidate (receiver, sender) pairs, i != j, sorted by (i, j); a superset of the
        pairs closer than ``radius_m`` (loss-free: only alive senders)."""
        n = self.n
        rec = np.flatnonzero(receivers)
        if self.lossy:
            send = np.flatnonzero(self._ring_send.any(axis=0))
            ref = self._ring_p[self._calls % self.window]
            valid = self._ring_t > -np.inf
            spread = self._ring_p[valid] - ref[None]
            reach = radius_m + math.sqrt(float(np.einsum("kij,kij->ki", spread,
                                                         spread).max(initial=0.0)))
            pts = ref[send]
        else:
            send = np.flatnonzero(self.sender_alive())
            pts, reach = self.p_W[send], radius_m
        if rec.size == 0 or send.size == 0:
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        if n <= BRUTE_FORCE_MAX_N:
            i = np.repeat(rec, send.size)
            j = np.tile(send, rec.size)
        else:
            own = self.own_p_W[rec]
            search = reach * (1.0 + _SLACK) + 1e-12
            if not self.lossy and rec.size == send.size and np.array_equal(rec, send) \
                    and np.array_equal(own, pts):  # one tree: the common, delay-free case
                ab = cKDTree(pts).query_pairs(search, output_type="ndarray")
                a, b = rec[ab[:, 0]], rec[ab[:, 1]]
                i, j = np.concatenate([a, b]), np.concatenate([b, a])
            else:
                hits = cKDTree(own).sparse_distance_matrix(cKDTree(pts), search,
                                                           output_type="ndarray")
                i, j = rec[hits["i"]], send[hits["j"]]
            order = np.argsort(i * n + j, kind="stable")
            i, j = i[order], j[order]
        off = i != j
        return i[off], j[off]
