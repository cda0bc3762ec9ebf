"""Accumulates the team's samples during a run and freezes them into a Trajectory."""

from __future__ import annotations

import numpy as np

from mjquad.io.result import Trajectory
from mjquad.physics.rotor import RotorBank
from mjquad.state import Reference, TeamState

_FIELDS = ("t_s", "p_W", "q_WB", "v_W", "w_B", "p_ref_W", "yaw_ref_rad", "u", "rotor_cmd_rpm",
           "rotor_speed_rpm", "thrust_n", "active", "z_meas_m", "slot_W", "leader", "wind_W",
           "drag_W")


class TrajectoryLog:
    """Per-control-step samples of N drones."""

    def __init__(self, n_drones: int) -> None:
        self.n = n_drones
        self._rows: dict[str, list] = {k: [] for k in _FIELDS}

    def __len__(self) -> int:
        return len(self._rows["t_s"])

    def append(self, t_s: float, state: TeamState, ref: Reference, u: np.ndarray,
               rotors: RotorBank, thrust_n: np.ndarray, active: np.ndarray,
               z_meas_m: np.ndarray, extras: dict | None = None) -> None:
        """Adds one sample (arrays are copied). ``extras`` may carry slot_W and leader."""
        r = self._rows
        r["t_s"].append(t_s)
        r["p_W"].append(state.p_W)
        r["q_WB"].append(state.q_WB)
        r["v_W"].append(state.v_W)
        r["w_B"].append(state.w_B)
        r["p_ref_W"].append(ref.p_W.copy())
        r["yaw_ref_rad"].append(ref.yaw_rad.copy())
        r["u"].append(u.copy())
        r["rotor_cmd_rpm"].append(rotors.cmd_rpm.copy())
        r["rotor_speed_rpm"].append(rotors.speed_rpm.copy())
        r["thrust_n"].append(thrust_n.copy())
        r["active"].append(active.copy())
        r["z_meas_m"].append(np.array(z_meas_m, dtype=float))
        extras = extras or {}
        r["slot_W"].append(np.array(extras.get("slot_W", ref.p_W), dtype=float))
        r["leader"].append(int(extras.get("leader", 0)))
        for key in ("wind_W", "drag_W"):
            r[key].append(np.array(extras.get(key, np.zeros((self.n, 3))), dtype=float))

    def freeze(self) -> Trajectory:
        """The samples as a :class:`Trajectory` of stacked arrays."""
        n = self.n
        empty = {"t_s": (0,), "yaw_ref_rad": (0, n), "active": (0, n), "z_meas_m": (0, n),
                 "leader": (0,)}
        out = {}
        for k, rows in self._rows.items():
            if rows:
                out[k] = np.asarray(rows) if k in ("t_s", "leader") else np.stack(rows)
            else:
                width = 3 if k in ("p_W", "v_W", "w_B", "p_ref_W", "slot_W", "wind_W",
                                   "drag_W") else 4
                out[k] = np.zeros(empty.get(k, (0, n, width)))
        return Trajectory(**out)
