"""TeamArena: the world that N quadrotors fly in (options, floor, obstacles, vehicles)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from dm_control import composer

from mjquad.physics.mjcf_tree import gc_paused
from mjquad.physics.vehicle import Quadrotor
from mjquad.state import Obstacle

INTEGRATORS = ("Euler", "implicitfast", "implicit")
#: Geom group of the obstacles (what the ray sensors see).
OBSTACLE_GROUP = 1


class TeamArena(composer.Arena):
    """A composer Arena holding the world options, a floor, obstacles and N vehicles.

    The world, not the vehicle, owns timestep, integrator and gravity (an attached model's
    ``<option>`` is dropped by MuJoCo). MuJoCo's own fluid model is switched off (density and
    viscosity 0) because the body drag of :mod:`mjquad.physics.aero` is the model used; air density
    and wind are therefore world properties held by the task's aerodynamics.

    MuJoCo's sensor stage is switched off by default (``mujoco_sensors=False``): the vehicle's
    gyro and accelerometer stay in the model, but nothing in the simulation reads
    ``sensordata`` (:mod:`mjquad.physics.sensors` samples the state), and the accelerometer
    alone makes every ``mj_step`` run ``mj_rnePostConstraint`` for all bodies (15-18 % of a
    team's step). The dynamics are the same either way: sensors do not act on the state.
    """

    def _build(
        self,
        *,
        n_drones: int,
        physics_timestep_s: float,
        obstacles: Sequence[Obstacle] = (),
        integrator: str = "Euler",
        linear_transmission: bool = True,
        visual_geoms: bool = False,
        model_path=None,
        floor_size_m: float = 500.0,
        name: str = "team_arena",
        cached_vehicle: bool = True,
        mujoco_sensors: bool = False,
    ) -> None:
        """Builds the arena.

        Args:
            n_drones: Team size N >= 1.
            physics_timestep_s: MuJoCo timestep, s (> 0).
            obstacles: Static boxes and cylinders standing in the world.
            integrator: One of :data:`INTEGRATORS` (RK4 is excluded: dm_control's stepping
                keeps kinematics current with mj_step2/mj_step1, which RK4 does not support).
            linear_transmission: See :mod:`mjquad.physics.vehicle`.
            visual_geoms: Keep the vehicles' visual-only geoms (for MuJoCo rendering).
            model_path: Vehicle MJCF; defaults to the shipped `os4.xml`.
            floor_size_m: Half-extent of the floor plane, m.
            name: Model name.
            cached_vehicle: Copy the vehicle tree parsed once per process (see
                :class:`~mjquad.physics.vehicle.Quadrotor`; the same compiled model). False
                parses the file once per drone (the reference path).
            mujoco_sensors: Compute the model's MuJoCo sensors (``sensordata``) at every step.

        Raises:
            ValueError: on a non-positive size or timestep, or an unknown integrator.
        """
        if n_drones < 1:
            raise ValueError(f"n_drones must be >= 1, got {n_drones!r}")
        if not physics_timestep_s > 0:
            raise ValueError(f"physics timestep must be > 0, got {physics_timestep_s!r}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        super()._build(name=name)
        root = self._mjcf_root
        root.option.timestep = physics_timestep_s
        root.option.integrator = integrator
        root.option.gravity = (0.0, 0.0, -9.81)
        root.option.density = 0.0
        root.option.viscosity = 0.0
        if not mujoco_sensors:
            root.option.flag.sensor = "disable"
        root.visual.headlight.ambient = (0.4, 0.4, 0.4)
        root.visual.map.zfar = 5000.0
        root.asset.add(
            "texture", name="grid", type="2d", builtin="checker", width=512, height=512,
            rgb1=(0.25, 0.3, 0.35), rgb2=(0.2, 0.25, 0.3),
        )
        root.asset.add("material", name="grid", texture="grid", texrepeat=(200, 200))
        self._floor = root.worldbody.add(
            "geom", name="floor", type="plane", size=(floor_size_m, floor_size_m, 0.1),
            material="grid", friction=(1.0, 0.005, 0.0001),
        )
        self._obstacles = tuple(obstacles)
        self._obstacle_geoms = [
            _add_obstacle(root.worldbody, k, ob) for k, ob in enumerate(self._obstacles)
        ]
        with gc_paused():
            self._drones = [
                Quadrotor(name=f"drone{i}", linear_transmission=linear_transmission,
                          visual_geoms=visual_geoms, model_path=model_path,
                          cached=cached_vehicle)
                for i in range(n_drones)
            ]
            # Default pose (qpos0): a grid 2 m apart, 1 m up, so nothing overlaps before the
            # task places the team.
            side = int(np.ceil(np.sqrt(n_drones)))
            self._frames = [
                drone.attach_free(self, (2.0 * (i % side), 2.0 * (i // side), 1.0))
                for i, drone in enumerate(self._drones)
            ]

    @property
    def drones(self) -> list[Quadrotor]:
        """The team's vehicles, drone 0 first."""
        return list(self._drones)

    @property
    def freejoints(self) -> list:
        """The free joint of each vehicle (on its attachment frame)."""
        return [drone.root_joint for drone in self._drones]

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        return self._obstacles

    @property
    def obstacle_geoms(self) -> list:
        return list(self._obstacle_geoms)

    @property
    def floor(self):
        return self._floor


def _add_obstacle(worldbody, index: int, ob: Obstacle):
    if ob.shape == "box":
        half = [0.5 * s for s in ob.size_m]
        return worldbody.add(
            "geom", name=f"obstacle{index}", type="box", pos=ob.center_m, size=half,
            rgba=(0.8, 0.3, 0.2, 1.0), group=OBSTACLE_GROUP,
        )
    if ob.shape == "cylinder":
        radius, height = ob.size_m
        return worldbody.add(
            "geom", name=f"obstacle{index}", type="cylinder", pos=ob.center_m,
            size=(radius, 0.5 * height), rgba=(0.8, 0.3, 0.2, 1.0), group=OBSTACLE_GROUP,
        )
    raise ValueError(f"obstacle {index}: shape must be 'box' or 'cylinder', got {ob.shape!r}")
