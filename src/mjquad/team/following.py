"""The followers' step of the leader-follower guidance: each aims at its slot around its
leader's last broadcast reference, from the message its radio delivered (step 4 of
:mod:`mjquad.team.leader_follower`)."""

from __future__ import annotations

import numpy as np

from mjquad.team import kernels

_ZERO3 = np.zeros(3)


def groups(fol: np.ndarray, leaders: np.ndarray, radio, uniform: int | None
           ) -> list[tuple[int, np.ndarray]]:
    """The followers by (leader, stamp of the newest message they have from it), ascending.

    Args:
        fol: Running members that follow, ascending, (k,).
        leaders: Whom each member follows, (N,).
        radio: The team's radio (:class:`~mjquad.team.radio.Radio` interface).
        uniform: The leader every member follows, if one.
    """
    if uniform is not None and radio.common_view:
        return [(uniform, fol)]  # one leader, one message from it heard by all
    heads = leaders[fol]
    stamps = radio.stamps(fol, heads)
    if (heads == heads[0]).all() and (stamps == stamps[0]).all():
        return [(int(heads[0]), fol)]
    by_key: dict[tuple[int, float], list[int]] = {}
    for i, L, stamp in zip(fol.tolist(), heads.tolist(), stamps.tolist(), strict=True):
        by_key.setdefault((L, stamp), []).append(i)
    return [(L, np.array(g)) for (L, _), g in by_key.items()]


def follow(t: float, grouped: list[tuple[int, np.ndarray]], radio, v_last: np.ndarray,
           last_table: np.ndarray, last_msg: np.ndarray, altitude_m: float, aim: np.ndarray,
           v_ff: np.ndarray, a_ff: np.ndarray) -> None:
    """Followers' aims and feed-forward velocities and accelerations, vectorised per group.

    A follower with no slot from its leader yet keeps its last feed-forward velocity. Writes
    the rows of ``aim`` (m), ``v_ff`` (m/s) and ``a_ff`` (m/s^2), and records in
    ``last_table`` / ``last_msg`` (object arrays, (N,)) the table each follower flies.

    Args:
        t: Time now, s.
        grouped: (leader, followers) from :func:`groups`.
        radio: The team's radio.
        v_last: Last step's feed-forward velocities, (N, 3) m/s.
        last_table, last_msg: Per member, the table it followed and its message.
        altitude_m: Mission altitude, m.
        aim, v_ff, a_ff: Outputs, (N, 3).
    """
    n = len(aim)
    for L, group in grouped:
        heard = radio.payload_of(int(group[0]), L)
        msg = None if heard is None else heard.lead
        if msg is None:  # no slot from this leader yet: keep going as before
            v_ff[group] = v_last[group]
            continue
        has, stacked = msg.table.at_stacked(t, n)
        slotted = has[group]
        with_slot = group
        if not slotted.all():
            with_slot = group[slotted]
            v_ff[group[~slotted]] = v_last[group[~slotted]]
            if with_slot.size == 0:
                continue
        last_table[with_slot] = msg.table
        last_msg[with_slot] = msg
        # The slot relative to the leader's, and how it moves: the transition blend and the
        # turning of the formation frame (extrapolated over the message's age); the aim about
        # the leader's reference extrapolated so too, and velocity matching: the leader's
        # velocity plus the slot's own motion (kernels.follower_refs_reference).
        age = t - msg.t_s
        rel = stacked[:, with_slot] - stacked[:, L, None]
        rotated = kernels.rotate_stacked(rel.reshape(-1, 3),
                                         msg.heading_rad + msg.turn_rate_radps * age)
        kernels.follower_refs(with_slot, rotated, msg.turn_rate_radps, msg.turn_accel_radps2,
                              msg.ref_p_W, msg.ref_v_W,
                              _ZERO3 if msg.ref_a_W is None else msg.ref_a_W, age, altitude_m,
                              stacked[0], aim, v_ff, a_ff)
