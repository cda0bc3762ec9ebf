"""The OS4 quadrotor as a dm_control composer Entity, and its parameters read off the model.

`models/os4.xml` is the one home of the vehicle's physical constants. Python derives everything
it needs (mass, inertia, rotor geometry, spins, motor and rotor constants) from the compiled
model through :class:`VehicleParams`.

Transmissions. In `os4.xml` each rotor drives a thrust and a drag-torque actuator through a
site transmission, so the file is a complete MuJoCo model (its `hover` keyframe hovers on its
own). A site transmission costs O(nv) per actuator in `mj_transmission`, which makes one world
of N drones cost O(N^2) per step. With ``linear_transmission=True`` (the default for teams) the
entity re-expresses each actuator exactly: its moment about the body origin (``r x f`` plus the
site-frame torque) becomes the rotational gear of a joint transmission on the vehicle's free
joint (O(1) per actuator, body frame), and its force along the rotor axis, which a free joint's
world-frame translational gear cannot express, is applied by the task through ``xfrc_applied``
from the same ctrl. The tests check that both forms step identically.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from dm_control import composer, mjcf

from mjquad.physics import vehicle_file
from mjquad.resources import os4_model_path

ROTORS = 4


class Quadrotor(composer.Entity):
    """One OS4 quadrotor built from `os4.xml`.

    The model's own free joint is removed: the arena attaches the entity with a free joint on
    its attachment frame (composer's convention for free entities), named ``{name}/root/``.
    """

    def _build(
        self,
        name: str = "os4",
        *,
        model_path: str | Path | None = None,
        linear_transmission: bool = True,
        visual_geoms: bool = True,
        cached: bool = True,
    ) -> None:
        """Builds the entity.

        The body ``base`` of the file is flattened into the attachment frame (one MuJoCo body
        per vehicle instead of two: kinematics costs per body), so the file's ``base`` must sit
        at the frame origin with identity orientation and have no child bodies.

        Args:
            name: Model name, the prefix of every element after attachment.
            model_path: MJCF file; defaults to the shipped `os4.xml`.
            linear_transmission: Re-express site transmissions on the free joint (see module doc).
            visual_geoms: Keep the visual-only geoms (class ``visual``); they matter only for
                MuJoCo rendering, and cost kinematics time in large teams.
            cached: Copy a tree parsed once per process and file version (see
                :func:`~mjquad.physics.vehicle_file.template`; the same compiled model).
                False parses and processes the file for this entity alone (the reference
                path the tests compare against).
        """
        path = Path(model_path) if model_path is not None else os4_model_path()
        if cached:
            template = vehicle_file.template(str(path), path.stat().st_mtime_ns, visual_geoms)
            self._mjcf_root, inertial = template.copy(), template.inertial
        else:
            self._mjcf_root, inertial = vehicle_file.processed_tree(str(path), visual_geoms)
        self._mjcf_root.model = name
        self._linear_transmission = linear_transmission
        self._inertial = dict(inertial)
        self._base = None
        self._thrust = [self._mjcf_root.find("actuator", f"thrust{i + 1}") for i in range(ROTORS)]
        self._drag = [self._mjcf_root.find("actuator", f"drag{i + 1}") for i in range(ROTORS)]
        self._rotor_sites = [self._mjcf_root.find("site", f"rotor{i + 1}") for i in range(ROTORS)]
        missing = [
            n
            for n, e in zip(
                [f"thrust{i + 1}" for i in range(ROTORS)]
                + [f"drag{i + 1}" for i in range(ROTORS)]
                + [f"rotor{i + 1}" for i in range(ROTORS)],
                self._thrust + self._drag + self._rotor_sites,
                strict=True,
            )
            if e is None
        ]
        if missing:
            raise ValueError(f"{path}: missing elements {missing}")
        self._site_frames = vehicle_file.site_frames(str(path), path.stat().st_mtime_ns)
        # Spin from the drag gear as written (site frame): the drag torque opposes the spin.
        spin = [-np.sign(float(a.gear[5])) if a.gear is not None else 0.0 for a in self._drag]
        if 0.0 in spin:
            raise ValueError(f"{path}: drag actuator gears need a non-zero z torque, got {spin}")
        self._spin = np.array(spin)
        self._force_dir_B = np.array([
            self._site_frames[a.site.name][1] @ np.asarray(a.gear, dtype=float)[:3]
            for a in self.actuators
        ])

    @property
    def mjcf_model(self) -> mjcf.RootElement:
        return self._mjcf_root

    @property
    def base(self) -> mjcf.Element:
        """The body that carries mass, rotors and sensors (the attachment frame)."""
        if self._base is None:
            raise RuntimeError("the vehicle has no body until attach_free() is called")
        return self._base

    @property
    def thrust_actuators(self) -> list[mjcf.Element]:
        """Thrust actuators of rotors 1..4 (ctrl in N)."""
        return list(self._thrust)

    @property
    def drag_actuators(self) -> list[mjcf.Element]:
        """Drag-torque actuators of rotors 1..4 (ctrl in N m)."""
        return list(self._drag)

    @property
    def actuators(self) -> list[mjcf.Element]:
        """All eight actuators, thrust1..4 then drag1..4 (the ctrl layout per drone)."""
        return self.thrust_actuators + self.drag_actuators

    @property
    def rotor_sites(self) -> list[mjcf.Element]:
        """Rotor hub sites 1..4."""
        return list(self._rotor_sites)

    @property
    def root_joint(self) -> mjcf.Element:
        """The free joint added by :meth:`attach_free`."""
        return self._root_joint

    @property
    def spin(self) -> np.ndarray:
        """+1 for rotors turning counter-clockwise about their axis, -1 otherwise, shape (4,)."""
        return self._spin.copy()

    @property
    def linear_transmission(self) -> bool:
        return self._linear_transmission

    def attach_free(self, arena: composer.Arena, pos_m=(0.0, 0.0, 0.0)) -> mjcf.Element:
        """Attaches this entity to `arena` with a free joint; returns the attachment frame.

        Args:
            arena: The world.
            pos_m: Position of the frame in the default pose (qpos0), m; team members get
                distinct ones so that the default pose has no interpenetration.

        With linear transmission, the site actuators are rewritten onto that free joint here
        (the joint only exists once attached).
        """
        frame = arena.attach(self)
        frame.pos = pos_m
        frame.add("inertial", **self._inertial)
        joint = frame.add("freejoint", name="root")
        self._base = frame
        self._root_joint = joint
        if self._linear_transmission:
            for act in self.actuators:
                pos_B, R_BS = self._site_frames[act.site.name]
                gear_S = np.asarray(act.gear, dtype=float)
                moment_B = np.cross(pos_B, R_BS @ gear_S[:3]) + R_BS @ gear_S[3:]
                act.site = None
                act.joint = joint
                act.gear = [0.0, 0.0, 0.0, *moment_B]
        return frame

    def force_directions_B(self) -> np.ndarray:
        """Body-frame force per unit ctrl of each actuator (thrust1..4, drag1..4), shape (8, 3).

        Under linear transmission this part is applied through ``xfrc_applied`` by the task.
        """
        return self._force_dir_B.copy()


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of one vehicle, all derived from the compiled model.

    Attributes:
        mass_kg: Total mass m.
        inertia_kgm2: Principal inertia (Ixx, Iyy, Izz) about the CoM, body axes.
        gravity_mps2: Magnitude of the world's gravity g.
        rotor_pos_B: Rotor hub positions in the body frame, shape (4, 3), m.
        rotor_axis_B: Unit thrust directions in the body frame, shape (4, 3).
        spin: +1 for a rotor turning about +axis (counter-clockwise from above), -1 otherwise,
            shape (4,); derived from the drag actuators' gear signs (drag opposes spin).
        arm_length_m: Mean horizontal distance of the rotors from the CoM, l.
        motor_time_constant_s: First-order rotor speed lag.
        speed_range_rpm: (min, max) rotor speed.
        thrust_poly: Thrust polynomial coefficients (c0..c3), N / RPM**k.
        thrust_max_n: Upper ctrl limit of a thrust actuator, N.
        drag_ratio_m: Drag torque per thrust, Q / T, m.
        rotor_inertia_kgm2: Rotor inertia Jr about its spin axis.
        rotor_radius_m: Propeller radius R.
        rotor_pitch_rad: Blade pitch at the root, theta0 (blade-element model).
        rotor_twist_rad: Linear blade washout root to tip, theta_tw.
        rotor_lift_slope_per_rad: Blade section lift slope a, 1/rad.
        rotor_profile_drag: Blade section profile drag coefficient Cd.
        body_drag_area_m2: Drag coefficient times reference area per body axis, shape (3,).
    """

    mass_kg: float
    inertia_kgm2: np.ndarray
    gravity_mps2: float
    rotor_pos_B: np.ndarray
    rotor_axis_B: np.ndarray
    spin: np.ndarray
    arm_length_m: float
    motor_time_constant_s: float
    speed_range_rpm: tuple[float, float]
    thrust_poly: np.ndarray
    thrust_max_n: float
    drag_ratio_m: float
    rotor_inertia_kgm2: float
    rotor_radius_m: float
    rotor_pitch_rad: float
    rotor_twist_rad: float
    rotor_lift_slope_per_rad: float
    rotor_profile_drag: float
    body_drag_area_m2: np.ndarray

    @property
    def hover_thrust_n(self) -> float:
        """Thrust per rotor at hover, m g / 4, N."""
        return self.mass_kg * self.gravity_mps2 / ROTORS

    @classmethod
    def from_physics(cls, physics: mjcf.Physics, drone: Quadrotor) -> VehicleParams:
        """Reads the parameters of `drone` off the compiled model in `physics`.

        Raises:
            ValueError: if a required custom numeric is missing or a value is unphysical (the
                message names it), or if the CoM is not at the body origin.
        """
        model = physics.model
        prefix = drone.mjcf_model.model + "/"
        base = physics.bind(drone.base)
        if np.linalg.norm(base.ipos) > 1e-12:
            raise ValueError(f"{prefix}base: CoM must sit at the body origin, got ipos={base.ipos}")
        if np.linalg.norm(base.iquat - np.array([1.0, 0, 0, 0])) > 1e-9:
            raise ValueError(f"{prefix}base: inertia must be diagonal in body axes")

        def numeric(name: str, size: int) -> np.ndarray:
            try:
                value = np.array(model.numeric(prefix + name).data, dtype=float)
            except KeyError:
                raise ValueError(f"{prefix}: missing <numeric name={name!r}>") from None
            if value.size != size:
                raise ValueError(f"{prefix}{name}: expected {size} values, got {value.tolist()}")
            return value

        sites = physics.bind(drone.rotor_sites)
        if np.any(sites.bodyid != base.element_id):
            raise ValueError(f"{prefix}: rotor sites must belong to the base body")
        axes = []
        for quat in sites.quat:
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, quat)
            axes.append(R.reshape(3, 3)[:, 2])
        speed_range = numeric("rotor_speed_range_rpm", 2)
        tau = float(numeric("motor_time_constant_s", 1)[0])
        poly = numeric("thrust_poly", 4)
        blade = {k: float(numeric(k, 1)[0]) for k in (
            "rotor_blade_pitch_rad", "rotor_blade_twist_rad", "rotor_lift_slope_per_rad",
            "rotor_profile_drag")}
        checks = {
            "motor_time_constant_s": tau > 0,
            "rotor_speed_range_rpm": 0 <= speed_range[0] < speed_range[1],
            "thrust_poly": poly[0] == 0 and poly[1] == 0 and poly[2] > 0 and poly[3] >= 0,
            "rotor_blade_pitch_rad": blade["rotor_blade_pitch_rad"] > 0,
            "rotor_lift_slope_per_rad": blade["rotor_lift_slope_per_rad"] > 0,
            "rotor_profile_drag": blade["rotor_profile_drag"] >= 0,
        }
        for key, ok in checks.items():
            if not ok:
                raise ValueError(f"{prefix}{key}: unphysical value")
        thrust_ctrl = physics.bind(drone.thrust_actuators).ctrlrange
        return cls(
            mass_kg=float(model.body_subtreemass[base.element_id]),
            inertia_kgm2=np.array(base.inertia, dtype=float),
            gravity_mps2=float(np.linalg.norm(model.opt.gravity)),
            rotor_pos_B=np.array(sites.pos, dtype=float),
            rotor_axis_B=np.array(axes),
            spin=drone.spin,
            arm_length_m=float(np.mean(np.linalg.norm(sites.pos[:, :2], axis=1))),
            motor_time_constant_s=tau,
            speed_range_rpm=(float(speed_range[0]), float(speed_range[1])),
            thrust_poly=poly,
            thrust_max_n=float(np.min(thrust_ctrl[:, 1])),
            drag_ratio_m=float(numeric("rotor_drag_ratio_m", 1)[0]),
            rotor_inertia_kgm2=float(numeric("rotor_inertia_kgm2", 1)[0]),
            rotor_radius_m=float(numeric("rotor_radius_m", 1)[0]),
            rotor_pitch_rad=blade["rotor_blade_pitch_rad"],
            rotor_twist_rad=blade["rotor_blade_twist_rad"],
            rotor_lift_slope_per_rad=blade["rotor_lift_slope_per_rad"],
            rotor_profile_drag=blade["rotor_profile_drag"],
            body_drag_area_m2=numeric("body_drag_area_m2", 3),
        )


def shipped_params() -> VehicleParams:
    """Parameters of the shipped `os4.xml`, compiled alone in a minimal arena."""
    from dm_control import composer as _composer

    arena = _composer.Arena()
    drone = Quadrotor(name="os4")
    drone.attach_free(arena)
    physics = mjcf.Physics.from_mjcf_model(arena.mjcf_model)
    return VehicleParams.from_physics(physics, drone)
