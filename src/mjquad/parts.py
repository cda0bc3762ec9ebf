"""What a :class:`~mjquad.task.TeamTask` is made of: built parts and an episode's start.

:func:`mjquad.sim.build` makes both from a scenario; a test or a tuner may make them by hand.
Every part is an object of a declared role, so the task calls each method without asking
what the part can do.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from mjquad import validate
from mjquad.control.base import Controller
from mjquad.physics.aero import AeroComponent
from mjquad.physics.sensors import MeasurementSensor, PerfectSensors
from mjquad.physics.vehicle import VehicleParams
from mjquad.physics.wind import StillAir, WindField
from mjquad.state import TeamState
from mjquad.team.reference import ReferenceSource
from mjquad.team.sensing import NoObstacleSensor, ObstacleSensor


@dataclass(frozen=True)
class TeamParts:
    """The built parts a task composes.

    Attributes:
        params: Vehicle parameters, derived from the compiled model (every member is the
            same vehicle).
        reference: Per-drone reference source (mission, formation, avoidance).
        controller: One vectorised controller for the team, or None to take rotor speed
            commands [RPM] from the dm_env action (shape (N * 4,)), for learning agents.
        aero: Aerodynamic and rotor-inertia components, applied every physics step.
        wind: Wind field (still air by default).
        sensors: What the controllers see (the truth by default).
        obstacle_sensor: Obstacle sensor whose hits go to the reference source (none by
            default).
    """

    params: VehicleParams
    reference: ReferenceSource
    controller: Controller | None = None
    aero: tuple[AeroComponent, ...] = ()
    wind: WindField = field(default_factory=StillAir)
    sensors: MeasurementSensor = field(default_factory=PerfectSensors)
    obstacle_sensor: ObstacleSensor = field(default_factory=NoObstacleSensor)

    def __post_init__(self) -> None:
        roles = {"reference": ReferenceSource, "wind": WindField, "sensors": MeasurementSensor,
                 "obstacle_sensor": ObstacleSensor}
        for name, role in roles.items():
            if not isinstance(getattr(self, name), role):
                raise TypeError(f"TeamParts.{name} must be a {role.__name__}, got "
                                f"{type(getattr(self, name)).__name__}")
        if self.controller is not None and not isinstance(self.controller, Controller):
            raise TypeError(f"TeamParts.controller must be a Controller or None, got "
                            f"{type(self.controller).__name__}")
        bad = [type(c).__name__ for c in self.aero if not isinstance(c, AeroComponent)]
        if bad:
            raise TypeError(f"TeamParts.aero must hold AeroComponents, got {bad}")


@dataclass(frozen=True)
class Episode:
    """How an episode starts.

    Attributes:
        initial_state: Team state at reset (e.g. standing on the floor), rows (N, ...).
        seed: Seed of the episode's ``np.random.Generator`` (radio losses, sensor noise,
            turbulence); composer's own ``random_state`` is not used.
        failures: (drone, t_s) pairs at which that drone's motors are cut.
        initial_rotor_rpm: Rotor speed at reset, RPM, or ``"hover"`` for the speed whose
            thrust is m g / 4 (a team that starts in the air).
    """

    initial_state: TeamState
    seed: int = 0
    failures: tuple[tuple[int, float], ...] = ()
    initial_rotor_rpm: float | Literal["hover"] = 0.0

    @property
    def n_drones(self) -> int:
        """Team size N."""
        return int(np.shape(self.initial_state.p_W)[0])

    def check(self, n_drones: int) -> None:
        """Raises ValueError if the episode does not fit a team of ``n_drones``."""
        s = self.initial_state
        for name in ("p_W", "q_WB", "v_W", "w_B"):
            value = getattr(s, name)
            shape = np.shape(value)
            width = 4 if name == "q_WB" else 3
            if not isinstance(value, np.ndarray) or shape != (n_drones, width):
                raise ValueError(f"initial_state.{name} must be a numpy array of shape "
                                 f"({n_drones}, {width}), got {type(value).__name__} of shape "
                                 f"{shape}")
            if not np.issubdtype(value.dtype, np.number) or not np.isfinite(value).all():
                raise ValueError(f"initial_state.{name} must be finite numbers, got "
                                 f"{value.tolist()!r:.80}")
        norms = np.linalg.norm(s.q_WB, axis=1)
        if np.any(norms < 1e-9):
            raise ValueError(f"initial_state.q_WB of drone(s) "
                             f"{np.flatnonzero(norms < 1e-9).tolist()} is zero: not a rotation")
        validate.integer("seed", self.seed, lo=0)  # (the episode's Generator takes any)
        for drone, at in self.failures:
            if not 0 <= drone < n_drones:
                raise ValueError(f"failure of drone {drone}: the team has {n_drones} drones")
            if not at >= 0:  # (NaN too)
                raise ValueError(f"failure of drone {drone} at {at} s: must be >= 0")
        rpm = self.initial_rotor_rpm
        if isinstance(rpm, str) and rpm != "hover":
            raise ValueError(f"initial_rotor_rpm must be a speed in RPM or 'hover', got {rpm!r}")
        if not isinstance(rpm, str):
            validate.number("initial_rotor_rpm", rpm, lo=0.0)  # (RPM, or 'hover')

