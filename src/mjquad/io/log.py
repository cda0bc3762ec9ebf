"""Accumulates the team's samples during a run and freezes them into a Trajectory.

:class:`TrajectoryLog` keeps every sample (short runs, tests, tuning); a streamed run uses
:class:`mjquad.io.stream.StreamLog`, which has the same ``append`` and ``freeze``.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from mjquad.io.result import Trajectory
from mjquad.physics.rotations import euler_zyx
from mjquad.physics.rotor import RotorBank
from mjquad.state import Reference, TeamState

_FIELDS = ("t_s", "p_W", "q_WB", "v_W", "w_B", "p_ref_W", "yaw_ref_rad", "u", "rotor_cmd_rpm",
           "rotor_speed_rpm", "thrust_n", "active", "z_meas_m", "slot_W", "leader", "wind_W",
           "drag_W", "p_meas_W", "p_est_W", "v_est_W", "rpy_est_rad")
#: What the sensors and the state estimator returned (``extras`` keys; the truth by default).
ESTIMATES = ("p_meas_W", "p_est_W", "v_est_W", "rpy_est_rad")
_ESTIMATE_KEYS = frozenset(ESTIMATES)
#: Fields a :class:`TrajectoryLog` stores only once a sample differs from their default: the
#: estimates that are the very truth arrays (perfect sensors), and the wind and drag no sample
#: gave (still air, no body drag: zeros). The Trajectory then shares the truth's array or
#: gets zeros that take no memory until written.
_TRUTH_OF = {"p_meas_W": "p_W", "p_est_W": "p_W", "v_est_W": "v_W"}
_ZERO_UNLESS_GIVEN = ("wind_W", "drag_W")
_NOTHING_LAZY: frozenset[str] = frozenset()


def field_layout(n_drones: int) -> dict[str, tuple[tuple[int, ...], type]]:
    """Shape of one sample and dtype of each Trajectory field, for N drones."""
    n = n_drones
    width = {"p_W": 3, "q_WB": 4, "v_W": 3, "w_B": 3, "p_ref_W": 3, "u": 4, "rotor_cmd_rpm": 4,
             "rotor_speed_rpm": 4, "thrust_n": 4, "slot_W": 3, "wind_W": 3, "drag_W": 3,
             **{k: 3 for k in ESTIMATES}}
    out: dict[str, tuple[tuple[int, ...], type]] = {}
    for k in _FIELDS:
        if k in ("t_s", "leader"):
            out[k] = ((), np.float64 if k == "t_s" else np.int64)
        elif k in width:
            out[k] = ((n, width[k]), np.float64)
        else:
            out[k] = ((n,), bool if k == "active" else np.float64)
    return out


def sample_values(t_s: float, state: TeamState, ref: Reference, u: np.ndarray,
                  rotors: RotorBank, thrust_n: np.ndarray, active: np.ndarray,
                  z_meas_m: np.ndarray, extras: dict | None, n: int) -> dict:
    """One sample's value of every Trajectory field (not copied; ``extras`` as in append)."""
    extras = extras or {}
    zeros = None
    if "wind_W" not in extras or "drag_W" not in extras:
        zeros = np.zeros((n, 3))
    return {"t_s": t_s, "p_W": state.p_W, "q_WB": state.q_WB, "v_W": state.v_W,
            "w_B": state.w_B, **estimates(state, extras), "p_ref_W": ref.p_W,
            "yaw_ref_rad": ref.yaw_rad, "u": u,
            "rotor_cmd_rpm": rotors.cmd_rpm, "rotor_speed_rpm": rotors.speed_rpm,
            "thrust_n": thrust_n, "active": active, "z_meas_m": z_meas_m,
            "slot_W": extras.get("slot_W", ref.p_W), "leader": int(extras.get("leader", 0)),
            "wind_W": extras.get("wind_W", zeros), "drag_W": extras.get("drag_W", zeros)}


def estimates(state: TeamState, extras: dict) -> dict:
    """The sensor and estimator series of ``extras`` (:data:`ESTIMATES`), the truth where
    absent, (N, 3) each."""
    out = {k: extras[k] for k in ESTIMATES if k in extras}
    if len(out) < len(ESTIMATES):
        truth = {"p_meas_W": state.p_W, "p_est_W": state.p_W, "v_est_W": state.v_W}
        for k, v in truth.items():
            out.setdefault(k, v)
        if "rpy_est_rad" not in out:
            out["rpy_est_rad"] = euler_zyx(state.q_WB)
    return out


def write_sample(b: dict[str, np.ndarray], k: int, t_s: float, state: TeamState,
                 ref: Reference, u: np.ndarray, rotors: RotorBank, thrust_n: np.ndarray,
                 active: np.ndarray, z_meas_m: np.ndarray, extras: dict | None,
                 lazy: frozenset[str] | set[str] = _NOTHING_LAZY) -> None:
    """Copies one sample into row ``k`` of the block ``b`` (every Trajectory field but those in
    ``lazy``, which the caller keeps; arguments as :meth:`TrajectoryLog.append`'s): one slice
    assignment per field."""
    b["t_s"][k] = t_s
    b["p_W"][k] = state.p_W
    b["q_WB"][k] = state.q_WB
    b["v_W"][k] = state.v_W
    b["w_B"][k] = state.w_B
    b["p_ref_W"][k] = ref.p_W
    b["yaw_ref_rad"][k] = ref.yaw_rad
    b["u"][k] = u
    b["rotor_cmd_rpm"][k] = rotors.cmd_rpm
    b["rotor_speed_rpm"][k] = rotors.speed_rpm
    b["thrust_n"][k] = thrust_n
    b["active"][k] = active
    b["z_meas_m"][k] = z_meas_m
    extras = extras or {}
    b["slot_W"][k] = extras.get("slot_W", ref.p_W)
    b["leader"][k] = int(extras.get("leader", 0))
    for key in _ZERO_UNLESS_GIVEN:
        if key not in lazy:
            b[key][k] = extras.get(key, 0.0)
    if extras.keys() >= _ESTIMATE_KEYS:
        for key in ESTIMATES:
            if key not in lazy:
                b[key][k] = extras[key]
    else:
        for key, value in estimates(state, extras).items():
            if key not in lazy:
                b[key][k] = value


class TrajectoryLog:
    """Per-control-step samples of N drones (all of them: memory grows with the run).

    Samples are written into preallocated blocks of rows per field (one slice assignment per
    field and step, no per-step allocation; about :attr:`BLOCK_DRONE_ROWS` drone-samples a
    block); :meth:`freeze` joins the blocks.

    An estimate that is, sample after sample, the very array of the truth (``extras["p_est_W"]
    is state.p_W``: perfect sensors), and a wind or drag no sample gives, is not copied: the
    frozen Trajectory shares the truth's array (then read-only, as is the truth's) or has
    zeros. From the first sample that differs, the field is stored as any other (the rows
    before it filled with what they were).
    """

    #: Every control step is kept.
    sample_stride = 1
    #: Drone-samples per preallocated block (rows = this / N, within 64..1024).
    BLOCK_DRONE_ROWS = 16384

    def __init__(self, n_drones: int) -> None:
        self.n = n_drones
        self._layout = field_layout(n_drones)
        self._rows = int(np.clip(self.BLOCK_DRONE_ROWS // max(n_drones, 1), 64, 1024))
        self._full: list[dict[str, np.ndarray]] = []
        #: Fields not stored while every sample has had their default (see the class doc).
        self._lazy = {*_TRUTH_OF, *_ZERO_UNLESS_GIVEN}
        self._split_lazy()
        self._block = self._new_block()
        self._k = 0  # rows used in the current block

    def _new_block(self) -> dict[str, np.ndarray]:
        return {k: np.empty((self._rows, *shape), dtype=dtype)
                for k, (shape, dtype) in self._layout.items() if k not in self._lazy}

    def __len__(self) -> int:
        return len(self._full) * self._rows + self._k

    def append(self, t_s: float, state: TeamState, ref: Reference, u: np.ndarray,
               rotors: RotorBank, thrust_n: np.ndarray, active: np.ndarray,
               z_meas_m: np.ndarray, extras: dict | None = None) -> None:
        """Adds one sample (arrays are copied). ``extras`` may carry slot_W, leader, wind_W,
        drag_W and the :data:`ESTIMATES` (each defaults to the truth)."""
        b, k = self._next_row()
        lazy = self._lazy
        if lazy:  # a lazy field given a value of its own is stored from now on
            given = extras or {}
            changed = [key for key in self._lazy_zeros if key in given]
            for key, src in self._lazy_truth:
                truth = getattr(state, src)
                if given.get(key, truth) is not truth:
                    changed.append(key)
            for key in changed:
                self._store(key)
        write_sample(b, k, t_s, state, ref, u, rotors, thrust_n, active, z_meas_m, extras,
                     lazy)
        self._k = k + 1

    def _split_lazy(self) -> None:
        """The lazy fields by kind: (field, truth field) pairs, and zeros unless given."""
        self._lazy_truth = tuple((k, v) for k, v in _TRUTH_OF.items() if k in self._lazy)
        self._lazy_zeros = tuple(k for k in _ZERO_UNLESS_GIVEN if k in self._lazy)

    def _store(self, key: str) -> None:
        """Stores ``key`` from now on: in the current block (its rows so far filled with their
        default) and in every new block."""
        self._lazy.discard(key)
        self._split_lazy()
        shape, dtype = self._layout[key]
        a = np.empty((self._rows, *shape), dtype=dtype)
        a[:self._k] = _default_rows(key, self._block, self._k)
        self._block[key] = a

    def _next_row(self) -> tuple[dict[str, np.ndarray], int]:
        """The block and row the next sample goes to (a full block is kept, a new one made);
        the caller writes the row, then advances ``_k``."""
        if self._k == self._rows:
            self._full.append(self._block)
            self._block, self._k = self._new_block(), 0
        return self._block, self._k

    def _stacked(self) -> dict[str, np.ndarray]:
        """Every field's samples so far, joined over the blocks (a field never stored: the
        truth's array itself, read-only, or zeros)."""
        blocks = [*self._full, {key: a[:self._k] for key, a in self._block.items()}]
        out = {key: np.concatenate([b[key] for b in blocks]) for key in self._layout
               if all(key in b for b in blocks)}
        for key in self._layout:
            if key in out:
                continue
            if key in self._lazy:  # no sample differed from the default
                if key in _TRUTH_OF:
                    out[key] = out[_TRUTH_OF[key]]
                    out[key].flags.writeable = False
                else:
                    shape, dtype = self._layout[key]
                    out[key] = np.zeros((len(self), *shape), dtype=dtype)
            else:  # stored from some block on: the earlier blocks' rows are the default
                out[key] = np.concatenate(
                    [b[key] if key in b else _default_rows(key, b, len(b["t_s"]))
                     for b in blocks])
        return out

    def freeze(self) -> Trajectory:
        """The samples as a :class:`Trajectory` of stacked arrays."""
        return Trajectory(**self._stacked())


def _default_rows(key: str, block: dict[str, np.ndarray], rows: int) -> np.ndarray:
    """The first ``rows`` rows of a field that has had its default so far in ``block`` (all
    lazy fields are (N, 3) per sample, as p_W)."""
    if key in _TRUTH_OF:
        return block[_TRUTH_OF[key]][:rows]
    return np.zeros((rows, *block["p_W"].shape[1:]))


class FieldLog(TrajectoryLog):
    """A :class:`TrajectoryLog` that keeps only some fields (batched tuning reads six of the
    21: a 200-drone world then writes a third of the bytes per step).

    Args:
        n_drones: Team size N.
        fields: Names of :class:`~mjquad.io.result.Trajectory` fields to keep.

    Raises:
        ValueError: for a name that is not a Trajectory field.
    """

    def __init__(self, n_drones: int, fields: tuple[str, ...]) -> None:
        unknown = [f for f in fields if f not in _FIELDS]
        if unknown or not fields:
            raise ValueError(f"FieldLog fields must be among {_FIELDS}, got {fields!r}")
        self.fields = tuple(dict.fromkeys(fields))
        super().__init__(n_drones)
        self._layout = {k: self._layout[k] for k in self.fields}
        self._lazy = set()  # (it writes every kept field)
        self._split_lazy()
        self._block = self._new_block()

    def append(self, t_s: float, state: TeamState, ref: Reference, u: np.ndarray,
               rotors: RotorBank, thrust_n: np.ndarray, active: np.ndarray,
               z_meas_m: np.ndarray, extras: dict | None = None) -> None:
        """As :meth:`TrajectoryLog.append`, the kept fields only."""
        b, k = self._next_row()
        values = sample_values(t_s, state, ref, u, rotors, thrust_n, active, z_meas_m, extras,
                               self.n)
        for key in self.fields:
            b[key][k] = values[key]
        self._k = k + 1

    def freeze(self) -> SimpleNamespace:  # type: ignore[override]
        """The kept fields, stacked, as attributes named as the Trajectory's: (T, ...) each."""
        return SimpleNamespace(**self._stacked())
