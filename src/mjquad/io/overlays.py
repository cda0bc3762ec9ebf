"""The sub-sampled 3-D overlays of a recording: trails, formation slots, leader-follower
links, the leader's safety zone, wind arrows, and the team centroid the 3-D eye follows (sent by
:class:`mjquad.io.recording.Recorder` one window at a time)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import rerun as rr

from mjquad.io.result import Trajectory
from mjquad.io.scene import send_split, time_column

#: Vertices of the safety-zone ring.
RING_VERTICES = 49
#: rerun's Arrow type of a batch of ``LineStrip3D`` (list of non-null float32 3-vectors).
STRIP_TYPE = pa.list_(pa.field("item", pa.list_(pa.field("item", pa.float32(), nullable=False),
                                                3), nullable=False))


class Trails:
    """The trail of each of N drones: every vertex added is sent (with the next window) as the
    whole strip so far, so the trail grows with the time cursor.

    Args:
        n: Team size N.
    """

    def __init__(self, n: int) -> None:
        self.n = n
        #: Per drone, its vertices so far (grown as needed), m, as the float32 rerun gets.
        self.vertices = np.empty((n, 16, 3), dtype=np.float32)
        self.count = np.zeros(n, dtype=np.int64)
        #: Strips not sent yet, per add: (drone, time s, vertex count) of each new vertex.
        self.pending: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def add(self, t_s: np.ndarray, p_W: np.ndarray, ok: np.ndarray) -> None:
        """Adds every drone's vertices p_W (k, N, 3) at times t_s (k,) where ``ok`` (k, N)."""
        ok = np.asarray(ok, dtype=bool)
        if not ok.any():
            return
        after = self.count[None] + np.cumsum(ok, axis=0)  # vertex count after each row
        need = int(after[-1].max())
        if need > self.vertices.shape[1]:
            grown = np.empty((self.n, max(need, 2 * self.vertices.shape[1]), 3), np.float32)
            grown[:, :self.vertices.shape[1]] = self.vertices
            self.vertices = grown
        jj, ii = np.nonzero(ok)
        self.vertices[ii, after[jj, ii] - 1] = p_W[jj, ii]
        self.count = after[-1]
        self.pending.append((ii, np.asarray(t_s, dtype=np.float64)[jj], after[jj, ii]))

    def emit(self, rec: rr.RecordingStream) -> None:
        """Sends the pending strips, one chunk per drone. All the strips (each a prefix of a
        drone's vertices) are converted to one Arrow list array, sliced per drone."""
        if not self.pending:
            return
        ii, t, counts = (np.concatenate(x) for x in zip(*self.pending, strict=True))
        self.pending = []
        order = np.argsort(ii, kind="stable")  # by drone, in time order
        ii, t, counts = ii[order], t[order], counts[order]
        offsets = np.concatenate([[0], np.cumsum(counts)])
        cap = self.vertices.shape[1]  # vertex k of drone i is row i * cap + k of the flat array
        idx = np.arange(offsets[-1]) + np.repeat(ii * cap - offsets[:-1], counts)
        flat = np.take(self.vertices.reshape(-1, 3), idx, axis=0)
        send_split(rec, [f"world/trails/{i}" for i in range(self.n)],
                   np.bincount(ii, minlength=self.n), t,
                   rr.LineStrips3D.columns(strips=_strip_array(offsets, flat)))


def _equal_strips(strips: np.ndarray) -> pa.Array:
    """Strips of equal length, (k, m, 3), as rerun's Arrow type."""
    k, m = strips.shape[:2]
    return _strip_array(np.arange(k + 1) * m, strips.reshape(-1, 3).astype(np.float32))


def _strip_array(offsets: np.ndarray, flat: np.ndarray) -> pa.Array:
    """Line strips as rerun's Arrow type: ``offsets`` (k + 1,) into the vertices ``flat``
    (m, 3) float32."""
    inner = pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)),
                                              type=STRIP_TYPE.value_type)
    return pa.ListArray.from_arrays(pa.array(offsets.astype(np.int32)), inner, type=STRIP_TYPE)


def rows_of(block: Trajectory, rows: np.ndarray) -> dict[str, np.ndarray]:
    """The fields of ``block`` at ``rows`` that :func:`emit` draws (copies)."""
    return {"t": block.t_s[rows], "p": block.p_W[rows], "slot": block.slot_W[rows],
            "lead": np.asarray(block.leader[rows], dtype=int),
            "active": np.asarray(block.active[rows], dtype=bool), "wind": block.wind_W[rows]}


def emit(rec: rr.RecordingStream, o: dict[str, np.ndarray], *, zone_radius_m: float,
         wind: bool) -> None:
    """Sends the slots, links, safety zone and wind arrows of the rows in ``o`` (see
    :func:`rows_of`), one chunk per entity."""
    r, n = len(o["t"]), o["p"].shape[1]
    if r == 0:
        return
    t = [time_column(o["t"])]
    lead = o["lead"]
    if n >= 2:
        rec.send_columns("world/slots", indexes=t, columns=rr.Points3D.columns(
            positions=o["slot"].reshape(-1, 3)).partition([n] * r))
        mate = o["active"] & (np.arange(n)[None] != lead[:, None])  # running followers
        pk, jk = np.nonzero(mate)
        segs = np.stack([o["p"][pk, lead[pk]], o["p"][pk, jk]], axis=1)
        rec.send_columns("world/links", indexes=t, columns=rr.LineStrips3D.columns(
            strips=_equal_strips(segs.reshape(-1, 2, 3))).partition(mate.sum(axis=1).tolist()))
    if zone_radius_m > 0:
        ang = np.linspace(0.0, 2.0 * np.pi, RING_VERTICES)
        ring = np.column_stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)]) * zone_radius_m
        lead_p = o["p"][np.arange(r), lead]
        rec.send_columns("world/safety_zone", indexes=t, columns=rr.LineStrips3D.columns(
            strips=_equal_strips(ring[None] + lead_p[:, None])))
    if wind:
        rec.send_columns("world/wind", indexes=t, columns=rr.Arrows3D.columns(
            origins=o["p"].reshape(-1, 3), vectors=0.5 * o["wind"].reshape(-1, 3))
            .partition([n] * r))


def team_centroid(p_W: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid of the running drones with a finite position per sample, and whether it
    exists: p_W (k, N, 3), active (k, N) -> ((k, 3) m, (k,) bool). Where no drone runs, the
    centroid of all finite positions is used."""
    finite = np.isfinite(p_W).all(axis=2)
    use = finite & active
    use = np.where(use.any(axis=1, keepdims=True), use, finite)
    count = use.sum(axis=1)
    total = np.where(use[:, :, None], p_W, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / np.maximum(count, 1)[:, None], count > 0


def emit_team(rec: rr.RecordingStream, t_s: np.ndarray, p_W: np.ndarray,
              active: np.ndarray) -> None:
    """Sends ``world/team``, the team centroid (a translation), at times t_s."""
    c, ok = team_centroid(p_W, active)
    if ok.any():
        rec.send_columns("world/team", indexes=[time_column(t_s[ok])],
                         columns=rr.Transform3D.columns(translation=c[ok]))
