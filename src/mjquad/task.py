"""TeamTask: the composer hooks that fly N quadrotors in one MuJoCo world.

The task receives built parts (:class:`~mjquad.parts.TeamParts`) and an episode's start
(:class:`~mjquad.parts.Episode`), as dm_control's locomotion tasks receive a walker and an
arena, and holds only the hooks. One control step (composer's order):
  before_step:    state -> measurement -> references -> controller U (N, 4) -> mixer ->
                  rotor speed commands (failed drones: 0)
  before_substep: rotor thrust (polynomial, ground effect) -> actuator ctrl; lift, drag and
                  rotor-inertia wrench -> xfrc_applied; motor lag advanced one physics step
  after_step:     contacts, divergence, the sample appended to the log, termination
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from dm_control import composer
from dm_control.composer.observation import observable

from mjquad.control.base import Controller
from mjquad.io.log import TrajectoryLog
from mjquad.parts import Episode, TeamParts
from mjquad.physics import kernels
from mjquad.physics import thrust as thrust_poly
from mjquad.physics.aero import AeroInput, BodyDrag
from mjquad.physics.arena import TeamArena
from mjquad.physics.mixer import Mixer
from mjquad.physics.rotations import quat_to_rotmat
from mjquad.physics.rotor import RotorBank
from mjquad.physics.view import TeamView
from mjquad.state import Event, Measurement, TeamState
from mjquad.team.reference import ReferenceSource


class DivergenceError(RuntimeError):
    """The simulation state became non-finite; the message names the drones."""


class TeamTask(composer.Task):
    """Flies a team with one vectorised controller (or rotor commands from the action).

    Args:
        arena: The world.
        parts: The built parts (reference, controller, aerodynamics, wind, sensors).
        episode: The initial state, seed, failures and initial rotor speed.
        control_timestep_s: Controller period; an integer multiple of the physics timestep.
        crash_speed_mps: Floor impact speed above which a drone has crashed.
        end_on_crash: End the episode when a drone crashes (else cut that drone's motors
            and go on: batched tuning, where each drone is a separate candidate).
        log_factory: Makes the episode's sample log for N drones (called at each reset);
            anything with :class:`~mjquad.io.log.TrajectoryLog`'s ``append`` and ``freeze``.
        guidance_timestep_s: Period of the reference source (radio, formation, avoidance), an
            integer multiple of the control period; None for every control step. Between
            updates each drone's reference moves on at its reference velocity.
        fused: Run each physics step's rotor forces and motor lag in the compiled kernel of
            :mod:`mjquad.physics.kernels` when the aerodynamic components are the standard
            ones (else, or with False, the numpy reference path of
            :meth:`apply_rotor_forces`; both give the same numbers to 1e-12).

    Raises:
        ValueError: if the control period is not a multiple of the physics step, or the
            episode does not fit the arena's team.
    """

    def __init__(self, arena: TeamArena, parts: TeamParts, episode: Episode, *,
                 control_timestep_s: float, crash_speed_mps: float = 2.0,
                 end_on_crash: bool = True,
                 log_factory: Callable[[int], TrajectoryLog] = TrajectoryLog,
                 guidance_timestep_s: float | None = None, fused: bool = True) -> None:
        self._arena = arena
        self.set_timesteps(control_timestep=control_timestep_s,
                           physics_timestep=arena.mjcf_model.option.timestep)
        #: The control period composer steps by, s (cached: the property is recomputed per call).
        self.cdt = float(self.control_timestep)
        self.n = len(arena.drones)
        episode.check(self.n)
        if not crash_speed_mps > 0:
            raise ValueError(f"crash_speed_mps must be > 0, got {crash_speed_mps!r}")
        self.parts = parts
        self.episode = episode
        self.params = parts.params
        self.crash_speed_mps = crash_speed_mps
        self.end_on_crash = end_on_crash
        self.log_factory = log_factory
        ratio = 1.0 if guidance_timestep_s is None else guidance_timestep_s / control_timestep_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(f"guidance_timestep_s must be an integer multiple of the control "
                             f"timestep {control_timestep_s}, got {guidance_timestep_s!r}")
        #: Control steps per guidance update.
        self.guidance_every = int(round(ratio))
        self.fused = fused
        #: Seconds spent compiling or loading the fused kernel at construction (0 if loaded).
        self.kernel_load_s = kernels.warm_up() if fused else 0.0
        self.mixer = Mixer(self.params)
        self.crashed: set[int] = set()
        self.sensed: list[tuple[float, np.ndarray]] = []
        self.log: TrajectoryLog | None = None
        self.events: list[Event] = []
        self.status = "completed"
        self.message = ""
        self.thrust_n = np.zeros((self.n, 4))
        self._bound_rotors = None  # the episode whose arrays the fused kernel has bound
        self._obs = {"team_state": observable.Generic(self._team_state_obs)}

    def set_episode(self, *, reference: ReferenceSource | None = None,
                    controller: Controller | None = None,
                    episode: Episode | None = None) -> None:
        """Replaces the next episode's reference source, controller and start (batched tuning
        re-uses one compiled world for many generations). Takes effect at the next reset."""
        changes = {}
        if reference is not None:
            changes["reference"] = reference
        if controller is not None:
            changes["controller"] = controller
        if changes:
            self.parts = dataclasses.replace(self.parts, **changes)
        if episode is not None:
            episode.check(self.n)
            self.episode = episode

    # ----------------------------------------------------------------------------- composer

    @property
    def root_entity(self) -> TeamArena:
        return self._arena

    @property
    def task_observables(self):
        return self._obs

    def action_spec(self, physics):
        from dm_env import specs

        n = self.n * 4 if self.parts.controller is None else 0
        lo, hi = self.params.speed_range_rpm
        return specs.BoundedArray((n,), np.float64, np.full(n, lo), np.full(n, hi), "rotor_rpm")

    def get_reward(self, physics) -> float:
        return 0.0

    def initialize_episode(self, physics, random_state) -> None:
        drones = self._arena.drones
        parts, ep = self.parts, self.episode
        self.view = TeamView(physics, drones)
        self.linear = drones[0].linear_transmission
        self.force_dir_B = drones[0].force_directions_B()[:4]  # thrust actuators' body-z force
        n = self.n
        self.rotors = RotorBank(self.params, n, physics.model.opt.timestep)
        rpm = (thrust_poly.invert(self.params.thrust_poly, self.params.hover_thrust_n)
               if ep.initial_rotor_rpm == "hover" else ep.initial_rotor_rpm)
        self.rotors.reset(np.full((n, 4), float(rpm)))
        self.mixer = Mixer(self.params)
        self._scalers = [c for c in parts.aero if c.scales_thrust]
        self._wrenchers = [c for c in parts.aero if c.adds_wrench]
        if parts.controller is not None:
            parts.controller.reset(n)
        self.view.set_state(physics, ep.initial_state)
        self.active = np.ones(n, dtype=bool)
        self.rng = np.random.default_rng(ep.seed)
        rng_sensors, rng_wind, rng_reference = self.rng.spawn(3)
        parts.sensors.reset(rng_sensors, ep.initial_state)
        parts.wind.reset(rng_wind, n)
        parts.reference.reset(rng_reference, ep.initial_state)
        parts.obstacle_sensor.reset()
        self._pending_failures = sorted(ep.failures, key=lambda f: f[1])
        self.events = []
        self.sensed = []
        self.crashed = set()
        self.status, self.message = "completed", ""
        self.log = self.log_factory(n)
        self._geom_drone = np.full(physics.model.ngeom, -1)
        for i, ids in enumerate(self.view.geom_ids):
            self._geom_drone[ids] = i
        self._floor_id = physics.bind(self._arena.floor).element_id
        self._u = np.zeros((n, 4))
        self._ref = None
        self._guide_t = 0.0
        self._steps = 0
        self._pending_hits: list[np.ndarray] | None = None
        self._kernel = (kernels.plan(self.params, parts.aero, self.force_dir_B, self.linear,
                                     physics.model.opt.timestep) if self.fused else None)
        self._drag_comp = next((c for c in parts.aero if isinstance(c, BodyDrag)), None)
        self._drag_out = np.zeros((n, 3))
        self._still_air = np.zeros((n, 3))
        self._air_still = parts.wind.still  # zeros everywhere: pass those, do not call it
        self._wrench_B = np.zeros((n, 3, 2))
        self._drag_W = np.zeros((n, 3))  # the last body drag applied, world frame, N
        self._drag_given = False
        self.thrust_n = np.zeros((n, 4))

    def before_step(self, physics, action, random_state) -> None:
        parts = self.parts
        if self._bound_rotors is not self.rotors:  # a new episode: bind its arrays once
            self._bind(physics)
        data = self._data
        t = float(data.time)
        self._apply_failures(t)
        state = self.view.state_of(data)
        if not kernels.all_finite(data.qpos, data.qvel):  # one pass over the world
            self._check_finite(t, state)  # (the state may have been edited between steps)
        meas = parts.sensors.measure(state, self.rotors.speed_rpm)
        parts.wind.step(self.cdt, state.v_W)
        if parts.obstacle_sensor.due():
            hits = parts.obstacle_sensor.scan(physics, state.p_W, self.view.body_ids,
                                              self.active)
            if any(len(h) for h in hits):
                self.sensed.append((t, np.concatenate([h for h in hits if len(h)])))
            self._pending_hits = (hits if self._pending_hits is None else
                                  [np.concatenate([a, b]) for a, b in
                                   zip(self._pending_hits, hits, strict=True)])
        if self._steps % self.guidance_every == 0:
            if self._pending_hits is not None:
                parts.reference.sense(self._pending_hits)
                self._pending_hits = None
            ref = parts.reference(t, state, self.active)
            self._guide_ref, self._guide_t = ref, t
        else:  # between guidance updates: move on at the reference velocity
            g = self._guide_ref
            ref = dataclasses.replace(g, p_W=g.p_W + g.v_W * (t - self._guide_t))
        self._steps += 1
        self._ref = ref
        if parts.controller is not None:
            u = parts.controller.compute(meas, ref, self.cdt)
            cmd = self.mixer.speeds_from_u(u, active=self.active)
            # The mixer clamps to the rotors' range before the inverse thrust map: count there
            # the rotor commands the rotors cannot give (the bank's clipping never sees them),
            # for the drones still flying.
            self.rotors.speed_saturations += self.mixer.last_rotor_saturations
        else:
            cmd = np.asarray(action, dtype=float).reshape(self.n, 4)
            u = self.mixer.u_from_thrust(thrust_poly.evaluate(self.params.thrust_poly, cmd))
        if not self.active.all():
            cmd[~self.active] = 0.0
            u[~self.active] = 0.0
        self._u = u
        self._meas = meas
        self.rotors.command(cmd)

    def before_substep(self, physics, action, random_state) -> None:
        if self._kernel is None:
            self.apply_rotor_forces(physics)
            self.rotors.advance()
            return
        if self._bound_rotors is not self.rotors:  # called without before_step (tests)
            self._bind(physics)
        pre, post = self._kernel_args
        thrust = np.empty((self.n, 4))
        if self._kernel.needs_wind and not self._air_still:
            data = self._data
            wind = np.ascontiguousarray(
                self.parts.wind(float(data.time), data.qpos[self._p_idx]), float)
        else:
            wind = self._still_air
        self.rotors.thrust_saturations += kernels.substep(*pre, wind, *post, thrust,
                                                          self._drag_out)
        self.thrust_n = thrust
        if self._drag_comp is not None:
            self._drag_comp.last_force_B = self._drag_out.copy()
            self._drag_to_world(self._drag_out)

    def _drag_to_world(self, force_B: np.ndarray) -> None:
        """Keeps the body drag just applied in the world frame, for the log: rotated with the
        attitude it was applied at (this physics step's start), not the step's end."""
        kernels.body_to_world(self._data.xmat, self.view.body_ids,
                              np.ascontiguousarray(force_B, float), self._drag_W)
        self._drag_given = True

    def _bind(self, physics) -> None:
        """This episode's raw MuJoCo data (its arrays are views that stay valid while the
        compiled world lives) and the fused kernel's arguments: the data arrays, the index
        maps, the rotor state and the constants; read once, not through dm_control's wrappers
        at every step."""
        data, view, rotors = physics.data.ptr, self.view, self.rotors
        self._data = data
        self._p_idx = view.qpos_idx[:, :3]
        if self._kernel is not None:
            self._kernel_args = (
                (data.xmat, data.qvel, data.site_xpos, data.ctrl, data.xfrc_applied,
                 view.body_ids, view.qvel_idx, view.rotor_site_ids, view.thrust_ids,
                 view.drag_ids, rotors.speed_rpm, rotors.cmd_rpm),
                self._kernel.args())
        self._bound_rotors = rotors

    def after_step(self, physics, random_state) -> None:
        parts = self.parts
        if self._bound_rotors is not self.rotors:
            self._bind(physics)
        data = self._data
        state = self.view.state_of(data)
        t = float(data.time)
        self.check_step(physics, t, state)
        extras = parts.reference.telemetry()
        if not self._air_still:  # (still air, no drag: not given, the log's zeros)
            extras["wind_W"] = parts.wind(t, state.p_W)
        if self._drag_given:
            extras["drag_W"] = self._drag_W  # (the log copies it)
        # The measurement of the state now: recorded with it, and the next step's controllers
        # receive this same one (MeasurementSensor.observe / measure).
        seen = parts.sensors.observe(state, self.rotors.speed_rpm)
        extras.update(p_meas_W=seen.p_W if seen.p_meas_W is None else seen.p_meas_W,
                      p_est_W=seen.p_W, v_est_W=seen.v_W, rpy_est_rad=seen.rpy_rad)
        self.log.append(t, state, self._ref, self._u, self.rotors, self.thrust_n, self.active,
                        self._meas.p_W[:, 2], extras)

    def check_step(self, physics, t: float, state: TeamState) -> None:
        """The checks after a control step: a non-finite state raises
        :class:`DivergenceError`; contacts end the episode (or cut a crashed drone's motors);
        a blocked reference source ends it."""
        data = self._data
        if not kernels.all_finite(data.qpos, data.qvel):
            self._check_finite(t, state)
        self._check_contacts(physics, t, state)
        if self.status == "completed" and self.parts.reference.status == "blocked":
            self._end("blocked", self.parts.reference.message, t, -1)

    def should_terminate_episode(self, physics) -> bool:
        return self.status != "completed"

    # ------------------------------------------------------------------------------ public

    def apply_rotor_forces(self, physics) -> None:
        """Writes the rotors' thrust and drag torque (actuator ctrl) and the lift, drag and
        rotor-inertia wrench (``xfrc_applied``) for the current rotor speeds; the motor lag is
        not advanced. :attr:`thrust_n` holds the thrusts applied, (N, 4) N."""
        view = self.view
        data = physics.data
        R = data.xmat[view.body_ids].reshape(self.n, 3, 3)
        scale = None
        torque_scale = None
        inp = None
        if self.parts.aero:
            qvel = data.qvel[view.qvel_idx]
            inp = AeroInput(R, qvel[:, :3], qvel[:, 3:], data.site_xpos[view.rotor_site_ids, 2],
                            self.rotors.speed_rpm, self.rotors.speed_rate(),
                            self.parts.wind(float(data.time), data.qpos[view.qpos_idx[:, :3]]))
            for comp in self._scalers:
                s = comp.thrust_scale(inp)
                scale = s if scale is None else scale * s
            for comp in self.parts.aero:
                if comp.scales_torque:  # the ground effect scales the thrust only
                    s = comp.torque_scale(inp)
                    torque_scale = s if torque_scale is None else torque_scale * s
        thrust = self.rotors.thrust(scale)
        data.ctrl[view.thrust_ids] = thrust
        data.ctrl[view.drag_ids] = self.rotors.drag_torque(torque_scale)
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
            self.n, 6)
        self.thrust_n = thrust
        drag = next((c for c in self.parts.aero if c.last_force_B is not None), None)
        if drag is not None:
            if self._bound_rotors is not self.rotors:
                self._bind(physics)
            self._drag_to_world(drag.last_force_B)

    def measurement(self, physics) -> Measurement:
        """What the controllers would see now (the measurement the next control step uses:
        taken once, so calling this does not advance the sensors again)."""
        return self.parts.sensors.observe(self.view.state(physics), self.rotors.speed_rpm)

    def all_events(self) -> list[Event]:
        """The task's and the reference source's events, in time order."""
        return sorted(self.events + list(self.parts.reference.events), key=lambda e: e.t_s)

    # ----------------------------------------------------------------------------- helpers

    @staticmethod
    def _check_finite(t: float, state: TeamState) -> None:
        """Raises :class:`DivergenceError` naming the drones whose state is not finite."""
        if np.isfinite(state.p_W.sum() + state.q_WB.sum() + state.v_W.sum() + state.w_B.sum()):
            return  # the common case: one finite sum (any NaN or inf makes the sum non-finite)
        bad = ~np.all(np.isfinite(np.concatenate(
            [state.p_W, state.q_WB, state.v_W, state.w_B], axis=1)), axis=1)
        if bad.any():
            raise DivergenceError(
                f"t={t:.3f} s: non-finite state of drone(s) {np.flatnonzero(bad).tolist()}")

    def _team_state_obs(self, physics) -> np.ndarray:
        s = self.view.state(physics)
        return np.concatenate([s.p_W, s.q_WB, s.v_W, s.w_B], axis=1)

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
        con = self._data.contact  # the raw MjData's: ncon rows
        g1, g2 = con.geom1, con.geom2
        if kernels.only_resting(g1, g2, self._geom_drone, self.active, self._floor_id):
            return  # the common case once a drone lies on the floor with its motors cut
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
        bad = (speed > self.crash_speed_mps) | (cos_tilt < 0.5)
        if bad.any() and not self.end_on_crash:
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
