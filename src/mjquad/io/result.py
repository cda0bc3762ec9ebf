"""What a simulation returns: arrays sampled at the control rate, events and metrics.

Recorders (rerun, metrics JSON, figures) consume these objects; nothing in the simulation loop
writes files or prints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mjquad.state import Event, Obstacle

#: Run outcomes, as written to the metrics JSON.
STATUSES = ("completed", "collision", "crashed", "diverged", "blocked")


@dataclass(frozen=True)
class Trajectory:
    """Team state sampled after every control step; T samples, N drones.

    Attributes:
        t_s: Sample times, shape (T,), s.
        p_W: Positions of the body origins (= CoM) in the world frame, shape (T, N, 3), m.
        q_WB: Body-to-world quaternions (w, x, y, z), shape (T, N, 4).
        v_W: Linear velocities in the world frame, shape (T, N, 3), m/s.
        w_B: Angular velocities in the body frame, shape (T, N, 3), rad/s.
        p_ref_W: Position references, shape (T, N, 3), m.
        yaw_ref_rad: Yaw references, shape (T, N), rad.
        u: Commanded U1 [N], U2, U3, U4 [N m] per drone, shape (T, N, 4).
        rotor_cmd_rpm: Rotor speed commands after saturation, shape (T, N, 4), RPM.
        rotor_speed_rpm: Actual rotor speeds (after the motor lag), shape (T, N, 4), RPM.
        thrust_n: Rotor thrusts applied, shape (T, N, 4), N.
        active: Whether each drone's motors are running, shape (T, N).
        z_meas_m: Altitude the controllers saw (noisy when a sensor says so), shape (T, N), m.
        slot_W: Ideal formation slot of each drone given the true leader state, (T, N, 3), m
            (the drone's own reference where it has no slot, e.g. a single drone).
        leader: Index of the team's leader at each sample, (T,).
        wind_W: Wind velocity at each drone, (T, N, 3), m/s.
        drag_W: Body drag force on each drone, world frame, (T, N, 3), N.
    """

    t_s: np.ndarray
    p_W: np.ndarray
    q_WB: np.ndarray
    v_W: np.ndarray
    w_B: np.ndarray
    p_ref_W: np.ndarray
    yaw_ref_rad: np.ndarray
    u: np.ndarray
    rotor_cmd_rpm: np.ndarray
    rotor_speed_rpm: np.ndarray
    thrust_n: np.ndarray
    active: np.ndarray
    z_meas_m: np.ndarray
    slot_W: np.ndarray
    leader: np.ndarray
    wind_W: np.ndarray
    drag_W: np.ndarray

    @property
    def n_drones(self) -> int:
        """Team size N."""
        return int(self.p_W.shape[1])


@dataclass(frozen=True)
class Result:
    """Everything one run produced.

    Attributes:
        scenario: Scenario name.
        controller: Controller type (``"pid"`` or ``"backstepping"``).
        seed: Seed of the run's random generator.
        status: One of :data:`STATUSES`.
        message: Why the run ended (empty when it completed).
        trajectory: Sampled team state.
        events: Chronological events.
        obstacles: Obstacles of the arena.
        roles: Role of each drone at the start (``"leader"`` or ``"follower"``).
        physics_steps: MuJoCo steps taken.
        physics_timestep_s: MuJoCo timestep, s.
        control_timestep_s: Controller period, s.
        wall_time_s: Wall-clock time of the stepping loop, s.
        counters: Named counts, e.g. rotor command saturations.
        metrics: Filled by :func:`mjquad.io.metrics.compute`.
        annotations: What recorders may draw beyond the trajectory: ``sensed`` (list of
            (t_s, (k, 3) hit points)), ``detours`` (planned half circles), ``zone_radius_m``.
    """

    scenario: str
    controller: str
    seed: int
    status: str
    message: str
    trajectory: Trajectory
    events: tuple[Event, ...]
    obstacles: tuple[Obstacle, ...]
    roles: tuple[str, ...]
    physics_steps: int
    physics_timestep_s: float
    control_timestep_s: float
    wall_time_s: float
    counters: dict[str, int] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    annotations: dict[str, Any] = field(default_factory=dict)

    @property
    def sim_time_s(self) -> float:
        """Simulated time covered, s."""
        return float(self.physics_steps * self.physics_timestep_s)
