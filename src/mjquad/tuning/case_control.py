"""The controller of a tuning world: each test row flies what its test asks of the candidate.

Rows of a whole-controller test (altitude, x, the mission tests, gust, heading) run the
candidate's controller on the test's reference. Rows of an attitude test (the seed's roll and
yaw steps) run the attitude law alone on fixed desired angles, with
U1 = m g / max(cos(phi) cos(theta), 0.2), in a controller instance of their own: its command
filter and integrals see only those rows' commands. (Until this split, one controller served
both and its ``attitude`` call ran on every row after ``compute``, so a backstepping
candidate's command filter stepped twice per period, to two different commands, and its
altitude and x tests in the ``all`` loop were scored on that corrupted filter.) Rows that leave
their envelope (:data:`ENVELOPE_M`, :data:`MAX_TILT_RAD`) get U = 0 (motors off) from then on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from mjquad.control.base import Controller

#: A drone farther than this from its reference, m, or tilted more, rad, has failed.
ENVELOPE_M, MAX_TILT_RAD = 15.0, 1.4
#: The attitude tests' collective: m g over the tilt's cosine, floored at this.
MIN_TILT_COS = 0.2


def rows_of(x, rows: np.ndarray):
    """A Measurement or Reference holding only ``rows`` of every array field."""
    return dataclasses.replace(x, **{f.name: getattr(x, f.name)[rows]
                                     for f in dataclasses.fields(x)
                                     if getattr(x, f.name) is not None})


class CaseController(Controller):
    """Batched controller of one tuning world (see the module docstring).

    Args:
        make: Builds the candidate's controller for a list of per-row gain sets.
        gains: One gain set per drone of the world.
        attitude_rows: (N,) bool, the rows of attitude tests.
        rpy_d: (N, 3) desired angles of the attitude rows, rad (other rows: unused).

    Attributes:
        full_rows, att_rows: Row indices of the two kinds of test.
        full, alone: Their controllers (None where a world has no row of that kind).
        failed: (N,) rows that left their envelope this episode.
    """

    name = "tuning"

    def __init__(self, make: Callable[[list], Controller], gains: Sequence,
                 attitude_rows: np.ndarray, rpy_d: np.ndarray) -> None:
        att = np.asarray(attitude_rows, dtype=bool)
        if len(gains) != len(att) or np.shape(rpy_d) != (len(att), 3):
            raise ValueError(f"one gain set, one attitude flag and one rpy_d row per drone: "
                             f"got {len(gains)}, {len(att)}, {np.shape(rpy_d)}")
        self.full_rows, self.att_rows = np.flatnonzero(~att), np.flatnonzero(att)
        self.full = make([gains[i] for i in self.full_rows]) if self.full_rows.size else None
        self.alone = make([gains[i] for i in self.att_rows]) if self.att_rows.size else None
        self.params = (self.full or self.alone).params
        self.rpy_d = np.asarray(rpy_d, dtype=float)
        self.failed = np.zeros(len(att), dtype=bool)

    def reset(self, n: int) -> None:
        if n != len(self.failed):
            raise ValueError(f"this controller flies {len(self.failed)} drones, got {n}")
        for ctl, rows in ((self.full, self.full_rows), (self.alone, self.att_rows)):
            if ctl is not None:
                ctl.reset(len(rows))
        self.failed[:] = False

    def compute(self, meas, ref, dt_s):
        if self.alone is None:  # one kind of row: the whole team's arrays, as they come
            u = self.full.compute(meas, ref, dt_s)
        else:
            u = np.empty((meas.p_W.shape[0], 4))
            if self.full is not None:
                F = self.full_rows
                u[F] = self.full.compute(rows_of(meas, F), rows_of(ref, F), dt_s)
            A = self.att_rows
            seen = rows_of(meas, A) if self.full is not None else meas
            p = self.params
            c = np.cos(seen.rpy_rad[:, 0]) * np.cos(seen.rpy_rad[:, 1])
            u[A, 0] = p.mass_kg * p.gravity_mps2 / np.maximum(c, MIN_TILT_COS)
            u[A, 1:] = self.alone.attitude(seen, self.rpy_d[A], dt_s)
        d = meas.p_W - ref.p_W
        far = np.sqrt(np.add.reduce(d * d, axis=1)) > ENVELOPE_M  # np.linalg.norm's sum
        tilted = np.abs(meas.rpy_rad[:, :2]).max(axis=1) > MAX_TILT_RAD
        self.failed |= far | tilted
        if self.failed.any():
            u[self.failed] = 0.0
        return u

    def attitude(self, meas, rpy_d: np.ndarray, dt_s: float) -> np.ndarray:
        """Each row's attitude law (its kind's controller) on ``rpy_d`` (N, 3)."""
        out = np.empty((meas.p_W.shape[0], 3))
        for ctl, rows in ((self.full, self.full_rows), (self.alone, self.att_rows)):
            if ctl is not None:
                out[rows] = ctl.attitude(rows_of(meas, rows), rpy_d[rows], dt_s)
        return out
