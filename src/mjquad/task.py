"""TeamTask: the composer hooks that fly N quadrotors in one MuJoCo world.

One control step (composer's order):
  before_step:    state -> measurement -> references -> controller U (N, 4) -> mixer ->
                  rotor speed commands (failed drones: 0)
  before_substep: rotor thrust (polynomial, ground effect) -> actuator ctrl; lift, drag and
                  rotor-inertia wrench -> xfrc_applied; motor lag advanced one physics step
  after_step:     contacts, divergence, the sample appended to the log, termination
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from dm_control import composer
from dm_control.composer.observation import observable

from mjquad.control.base import Controller
from mjquad.io.log import TrajectoryLog
from mjquad.physics import thrust as thrust_poly
from mjquad.physics.aero import AeroInput
from mjquad.physics.arena import TeamArena
from mjquad.physics.mixer import Mixer
from mjquad.physics.rotations import euler_rates, euler_zyx, quat_to_rotmat
from mjquad.physics.rotor import RotorBank
from mjquad.physics.vehicle import VehicleParams
from mjquad.physics.view import TeamView
from mjquad.state import Event, Measurement, Reference, TeamState

#: A plain reference source: (t_s, state) -> per-drone Reference. Richer sources (the
#: leader–follower logic) also have ``reset(rng, state)``, take the active mask as a third
#: argument and may expose ``events`` and ``telemetry()``.
ReferenceFn = Callable[[float, TeamState], Reference]
#: Wind velocity at each drone: (t_s, p_W (N, 3)) -> (N, 3) m/s.
WindFn = Callable[[float, np.ndarray], np.ndarray]


class DivergenceError(RuntimeError):
    """The simulation state became non-finite; the message names the drones."""


class TeamTask(composer.Task):
    """Flies a team with one vectorised controller (or rotor commands from the action)."""

    def __init__(
        self,
        arena: TeamArena,
        *,
        control_timestep_s: float,
        reference: ReferenceFn,
        initial_state: TeamState,
        controller: Controller | None,
        controller_factory: Callable[[VehicleParams], Controller] | None = None,
        aero: Callable[[VehicleParams], Sequence] | None = None,
        wind: WindFn | None = None,
        failures: Sequence[tuple[int, float]] = (),
        crash_speed_mps: float = 2.0,
        initial_rotor_rpm: float | str = 0.0,
        seed: int = 0,
        sensor=None,
        sensors=None,
        end_on_crash: bool = True,
    ) -> None:
        """Creates the task.

        Args:
            arena: The world.
            control_timestep_s: Controller period; an integer multiple of the physics timestep.
            reference: Per-drone reference source.
            initial_state: Team state at reset (e.g. standing on the floor).
            controller: A controller, or None to take rotor speed commands [RPM] from the
                action (shape (N * 4,), the dm_env interface for learning agents).
            controller_factory: Alternatively builds the controller from the vehicle parameters.
            aero: Builds the aerodynamic components from the vehicle parameters.
            wind: Wind field; none means still air.
            failures: (drone, t_s) pairs at which that drone's motors are cut.
            crash_speed_mps: Floor impact speed above which a drone has crashed.
            initial_rotor_rpm: Rotor speed at reset, RPM, or ``"hover"`` for the speed whose
                thrust is m g / 4 (a team that starts in the air).
            seed: Seed of the episode's ``np.random.Generator`` (radio losses, sensor noise);
                composer's own ``random_state`` is not used.
            sensor: Obstacle sensor (:class:`mjquad.team.sensing.RayFan`) whose hits go to the
                reference source's ``sense``; None for none.
            sensors: Builds the controllers' sensors from (n, rng)
                (:class:`mjquad.physics.sensors.SensorSuite`); None for perfect measurements.
            end_on_crash: End the episode when a drone crashes (else cut that drone's motors
                and go on: batched tuning, where each drone is a separate candidate).
        """
        self._arena = arena
        physics_dt = arena.mjcf_model.option.timestep
        self.set_timesteps(control_timestep=control_timestep_s, physics_timestep=physics_dt)
        self._reference = reference
        self._initial = initial_state
        self._controller = controller
        self._controller_factory = controller_factory
        self._aero_factory = aero
        self._wind = wind
        self._failures = tuple(failures)
        self._crash_speed = crash_speed_mps
        self._initial_rpm = initial_rotor_rpm
        self._seed = seed
        self._sensor = sensor
        self._sensors_factory = sensors
        self._end_on_crash = end_on_crash
        self.crashed: set[int] = set()
        self.sensors = None
        self.sensed: list[tuple[float, np.ndarray]] = []
        self.params: VehicleParams | None = None
        self.log: TrajectoryLog | None = None
        self.events: list[Event] = []
        self.status = "completed"
        self.message = ""
        self._obs = {"team_state": observable.Generic(self._team_state_obs)}

    # ----------------------------------------------------------------------------- composer

    @property
    def root_entity(self) -> TeamArena:
        return self._arena

    @property
    def task_observables(self):
        return self._obs

    def action_spec(self, physics):
        from dm_env import specs

        n = len(self._arena.drones) * 4 if self._controller_is_external else 0
        lo, hi = (0.0, 1.0) if self.params is None else self.params.speed_range_rpm
        return specs.BoundedArray((n,), np.float64, np.full(n, lo), np.full(n, hi), "rotor_rpm")

    def get_reward(self, physics) -> float:
        return 0.0

    def initialize_episode(self, physics, random_state) -> None:
        drones = self._arena.drones
        self.view = TeamView(physics, drones)
        self.params = VehicleParams.from_physics(physics, drones[0])
        for d in drones[1:]:
            other = VehicleParams.from_physics(physics, d)
            if other.mass_kg != self.params.mass_kg:
                raise ValueError("all team members must be the same vehicle")
        self.linear = drones[0].linear_transmission
        self.force_dir_B = drones[0].force_directions_B()[:4]  # thrust actuators' body-z force
        n = self.view.n
        dt = physics.model.opt.timestep
        self.rotors = RotorBank(self.params, n, dt)
        rpm = (thrust_poly.invert(self.params.thrust_poly, self.params.hover_thrust_n)
               if self._initial_rpm == "hover" else self._initial_rpm)
        self.rotors.reset(np.full((n, 4), float(rpm)))
        self.mixer = Mixer(self.params)
        self.aero = list(self._aero_factory(self.params)) if self._aero_factory else []
        self._scalers = [c for c in self.aero if c.scales_thrust]
        self._wrenchers = [c for c in self.aero if c.adds_wrench]
        if self._controller is None and self._controller_factory is not None:
            self._controller = self._controller_factory(self.params)
        if self._controller is not None:
            self._controller.reset(n)
        self.view.set_state(physics, self._initial)
        self.active = np.ones(n, dtype=bool)
        self.rng = np.random.default_rng(self._seed)
        if self._sensors_factory is not None:
            self.sensors = self._sensors_factory(n, self.rng.spawn(1)[0])
            self.sensors.reset(self._initial)
        if self._wind is not None and hasattr(self._wind, "reset"):
            self._wind.reset(self.rng.spawn(1)[0], n)
        self._rich_reference = hasattr(self._reference, "reset")
        if self._rich_reference:
            self._reference.reset(self.rng.spawn(1)[0], self._initial)
        self._pending_failures = sorted(self._failures, key=lambda f: f[1])
        self.events = []
        self.sensed = []
        self.crashed = set()
        self.status, self.message = "completed", ""
        self.log = TrajectoryLog(n)
        self._geom_drone = np.full(physics.model.ngeom, -1)
        for i, ids in enumerate(self.view.geom_ids):
            self._geom_drone[ids] = i
        self._floor_id = physics.bind(self._arena.floor).element_id
        self._u = np.zeros((n, 4))
        self._ref = None
        self._wrench_B = np.zeros((n, 3, 2))

    def before_step(self, physics, action, random_state) -> None:
        t = float(physics.data.time)
        self._apply_failures(t)
        state = self.view.state(physics)
        self._check_finite(t, state)
        meas = self._measure(state)
        if self._wind is not None and hasattr(self._wind, "step"):
            self._wind.step(self.control_timestep, state.v_W)
        if self._sensor is not None and self._sensor.due():
            hits = self._sensor.scan(physics, state.p_W, self.view.body_ids, self.active)
            self._reference.sense(hits)
            if any(len(h) for h in hits):
                self.sensed.append((t, np.concatenate([h for h in hits if len(h)])))
        if self._rich_reference:
            ref = self._reference(t, state, self.active)
        else:
            ref = self._reference(t, state)
        self._ref = ref
        if self._controller is not None:
            u = self._controller.compute(meas, ref, self.control_timestep)
            cmd = self.mixer.speeds_from_u(u)
        else:
            cmd = np.asarray(action, dtype=float).reshape(self.view.n, 4)
            u = self.mixer.u_from_thrust(thrust_poly.evaluate(self.params.thrust_poly, cmd))
        cmd[~self.active] = 0.0
        u[~self.active] = 0.0
        self._u = u
        self._meas = meas
        self.rotors.command(cmd)

    def before_substep(self, physics, action, random_state) -> None:
        view = self.view
        data = physics.data
        R = data.xmat[view.body_ids].reshape(view.n, 3, 3)
        scale = None
        inp = None
        if self.aero:
            qvel = data.qvel[view.qvel_idx]
            wind = (self._wind(float(data.time), data.qpos[view.qpos_idx[:, :3]])
                    if self._wind is not None else None)
            inp = AeroInput(R, qvel[:, :3], qvel[:, 3:], data.site_xpos[view.rotor_site_ids, 2],
                            self.rotors.speed_rpm, self.rotors.speed_rate(), wind)
            for comp in self._scalers:
                s = comp.thrust_scale(inp)
                scale = s if scale is None else scale * s
        thrust = self.rotors.thrust(scale)
        data.ctrl[view.thrust_ids] = thrust
        data.ctrl[view.drag_ids] = self.params.drag_ratio_m * thrust
        wrench_B = self._wrench_B  # (N, 3, 2): force and torque columns, body frame
        F_B, tau_B = wrench_B[:, :, 0], wrench_B[:, :, 1]
        if self.linear:
            np.matmul(thrust, self.force_dir_B, out=F_B)
        else:
            F_B[:] = 0.0
        tau_B[:] = 0.0
        for comp in self._wrenchers:
            comp.add_wrench_B(inp, F_B, tau_B)
        data.xfrc_applied[view.body_ids] = np.matmul(R, wrench_B).transpose(0, 2, 1).reshape(
            view.n, 6)
        self._thrust = thrust
        self.rotors.advance()

    def after_step(self, physics, random_state) -> None:
        state = self.view.state(physics)
        t = float(physics.data.time)
        self._check_finite(t, state)
        self._check_contacts(physics, t, state)
        if self.status == "completed" and getattr(self._reference, "status", "ok") == "blocked":
            self._end("blocked", self._reference.message, t, -1)
        extras = self._reference.telemetry() if hasattr(self._reference, "telemetry") else {}
        extras["wind_W"] = (self._wind(t, state.p_W) if self._wind is not None
                            else np.zeros((self.view.n, 3)))
        drag = next((c for c in self.aero if getattr(c, "last_force_B", None) is not None), None)
        extras["drag_W"] = (np.einsum("nij,nj->ni", self.view.rotation(physics), drag.last_force_B)
                            if drag is not None else np.zeros((self.view.n, 3)))
        self.log.append(t, state, self._ref, self._u, self.rotors, self._thrust, self.active,
                        self._meas.p_W[:, 2], extras)

    def should_terminate_episode(self, physics) -> bool:
        return self.status != "completed"

    def all_events(self) -> list[Event]:
        """The task's and the reference source's events, in time order."""
        extra = list(getattr(self._reference, "events", []))
        return sorted(self.events + extra, key=lambda e: e.t_s)

    # ----------------------------------------------------------------------------- helpers

    @property
    def _controller_is_external(self) -> bool:
        return self._controller is None and self._controller_factory is None

    @staticmethod
    def _check_finite(t: float, state: TeamState) -> None:
        """Raises :class:`DivergenceError` naming the drones whose state is not finite."""
        bad = ~np.all(np.isfinite(np.concatenate(
            [state.p_W, state.q_WB, state.v_W, state.w_B], axis=1)), axis=1)
        if bad.any():
            raise DivergenceError(
                f"t={t:.3f} s: non-finite state of drone(s) {np.flatnonzero(bad).tolist()}")

    def _team_state_obs(self, physics) -> np.ndarray:
        s = self.view.state(physics)
        return np.concatenate([s.p_W, s.q_WB, s.v_W, s.w_B], axis=1)

    def _measure(self, state: TeamState) -> Measurement:
        if self.sensors is not None:
            return self.sensors.measure(state, self.rotors.speed_rpm)
        rpy = euler_zyx(state.q_WB)
        return Measurement(state.p_W, state.v_W, rpy, euler_rates(rpy, state.w_B), state.w_B,
                           self.rotors.speed_rpm.copy())

    def _apply_failures(self, t: float) -> None:
        while self._pending_failures and self._pending_failures[0][1] <= t + 1e-9:
            drone, at = self._pending_failures.pop(0)
            if self.active[drone]:
                self.active[drone] = False
                self.events.append(Event(t, "failure", drone, f"drone {drone} motors cut"))

    def _check_contacts(self, physics, t: float, state: TeamState) -> None:
        ncon = physics.data.ncon
        if ncon == 0:
            return
        con = physics.data.contact
        g1, g2 = con.geom1[:ncon], con.geom2[:ncon]
        d1, d2 = self._geom_drone[g1], self._geom_drone[g2]
        pair = (d1 >= 0) & (d2 >= 0) & (d1 != d2)
        if pair.any():
            k = int(np.flatnonzero(pair)[0])
            a, b = sorted((int(d1[k]), int(d2[k])))
            self._end("collision", f"t={t:.2f} s: drone {a} collided with drone {b}", t, a)
            return
        one = (d1 >= 0) ^ (d2 >= 0)
        drone = np.where(d1 >= 0, d1, d2)[one]
        other = np.where(d1 >= 0, g2, g1)[one]
        hit = other != self._floor_id
        if hit.any():
            k = int(np.flatnonzero(hit)[0])
            name = physics.model.id2name(int(other[k]), "geom") or f"geom {other[k]}"
            self._end("collision", f"t={t:.2f} s: drone {drone[k]} hit {name}", t, drone[k])
            return
        on_floor = np.unique(drone)
        on_floor = on_floor[self.active[on_floor]]
        if on_floor.size == 0:
            return
        speed = np.linalg.norm(state.v_W[on_floor], axis=1)
        cos_tilt = quat_to_rotmat(state.q_WB[on_floor])[:, 2, 2]
        bad = (speed > self._crash_speed) | (cos_tilt < 0.5)
        if bad.any() and not self._end_on_crash:
            for d in on_floor[bad]:
                self.crashed.add(int(d))
                self.active[d] = False
                self.events.append(Event(t, "crashed", int(d), f"drone {d} hit the floor"))
            return
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            tilt = float(np.degrees(np.arccos(np.clip(cos_tilt[k], -1, 1))))
            self._end("crashed", f"t={t:.2f} s: drone {on_floor[k]} hit the floor at "
                      f"{speed[k]:.2f} m/s, tilt {tilt:.0f} deg", t, on_floor[k])

    def _end(self, status: str, message: str, t: float, drone: int) -> None:
        self.status, self.message = status, message
        if status != "blocked":  # the reference source logged its own blocked event
            self.events.append(Event(t, status, int(drone), message))
