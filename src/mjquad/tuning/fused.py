"""A tuning world's control step in one compiled call (the evaluator's default path).

The reference path flies a tuning world through :class:`~mjquad.task.TeamTask`'s hooks:
per control step the perfect sensors, the :class:`~mjquad.tuning.case_control.CaseController`
(the candidate's law on the whole-controller rows, its attitude law alone on the attitude
rows, the envelope), the mixer and the rotor command are a dozen kernel and numpy calls, and
the log's append a few more: about 350 µs of Python per control step for a 200-drone world,
more than MuJoCo's 280 µs (``benchmarks/bench_tuning.py``). :func:`control_step` does all of it
in one numba call from MuJoCo's arrays, and writes the sample into preallocated arrays; the
physics steps, with the rotor forces and motor lag, are the task's own ``before_substep``
and ``physics.step()``, and the checks after a step (contacts, crashes, a non-finite state)
the task's ``check_step``.

The arithmetic is the reference path's, kernel for kernel (the same
:mod:`mjquad.control.kernel` and :mod:`mjquad.physics.compiled` functions, called from here),
except for ``arcsin``, ``arctan2`` and ``tan``: numpy evaluates those with SVML, numba with
the C library, and the two differ in the last bit for a few per cent of arguments. So a fused
rollout is not bit-identical to the reference: the costs of stable candidates agree to about
1e-12 relative (``tests/test_tuning_fused.py``), and a search may take a different path when
two candidates' costs are that close.
"""

from __future__ import annotations

from types import SimpleNamespace

import numba
import numpy as np

from mjquad.control import kernel as law
from mjquad.control.backstepping import BacksteppingController
from mjquad.control.pid import PIDController
from mjquad.physics import compiled as ck
from mjquad.physics import kernels
from mjquad.physics.compiled import JIT_OPTIONS
from mjquad.physics.sensors import PerfectSensors
from mjquad.team.sensing import NoObstacleSensor
from mjquad.tuning.case_control import ENVELOPE_M, MAX_TILT_RAD, MIN_TILT_COS, CaseController

#: Column blocks of a row group's work matrix (m, GROUP_COLUMNS): the gathered measurement
#: (p, v, rpy, rates, rotor speeds), reference (p, v, a), the law's scratch, its U, and its
#: state (integral, command filter: last command, r, r_d, r_dd).
_P, _V, _RPY, _RATE, _RPM, _RP, _RV, _RA = 0, 3, 6, 9, 12, 16, 19, 22
_SCRATCH, _U, _INT, _CPREV, _R, _RD, _RDD = 25, 33, 37, 40, 43, 46, 49
GROUP_COLUMNS = 52
#: Rows of a group's vector work (5, m): reference yaw, sin(phi_d), phi_d, sin(theta_d),
#: theta_d.
GROUP_VECTORS = 5
#: Column blocks of the team's work matrix (N, TEAM_COLUMNS): p, v, q, w, rpy, Euler rates.
_TP, _TV, _TQ, _TW, _TRPY, _TRATE = 0, 3, 6, 10, 13, 16
TEAM_COLUMNS = 19
LAWS = {"pid": 0, "backstepping": 1}


@numba.njit(**JIT_OPTIONS)
def _law_rows(kind, alone, rows, G, W, Wv, team, speed, ref_p, ref_v, ref_a, ref_yaw, rpy_d, dt,
              m, mg, mg_min, inertia, a, h_per_rpm, started, integral_variant, u_out):
    """One row group's law: gathers its rows, runs the law's kernels, scatters U1..U4."""
    n = rows.shape[0]
    for k in range(n):
        i = rows[k]
        for j in range(3):
            W[k, _P + j] = team[i, _TP + j]
            W[k, _V + j] = team[i, _TV + j]
            W[k, _RPY + j] = team[i, _TRPY + j]
            W[k, _RATE + j] = team[i, _TRATE + j]
            W[k, _RP + j] = ref_p[i, j]
            W[k, _RV + j] = ref_v[i, j]
            W[k, _RA + j] = ref_a[i, j]
        for j in range(4):
            W[k, _RPM + j] = speed[i, j]
        Wv[0, k] = ref_yaw[i]
    p, v, rpy, rate = W[:, _P:_P + 3], W[:, _V:_V + 3], W[:, _RPY:_RPY + 3], W[:, _RATE:_RATE + 3]
    rp, rv, ra = W[:, _RP:_RP + 3], W[:, _RV:_RV + 3], W[:, _RA:_RA + 3]
    scratch, u = W[:, _SCRATCH:_SCRATCH + 8], W[:, _U:_U + 4]
    yaw, s_phi, phi, s_theta, theta = Wv[0], Wv[1], Wv[2], Wv[3], Wv[4]
    integral = W[:, _INT:_INT + 3]
    if kind == 0:
        law.pid_position(p, v, rpy, rate, rp, rv, ra, yaw, dt, m, mg, mg_min, G, integral,
                         scratch, s_phi, u)
    else:
        law.backstepping_position(p, v, rpy, rate, W[:, _RPM:_RPM + 4], rp, rv, ra, yaw, m, mg,
                                  mg_min, G, inertia, a, h_per_rpm, scratch, s_phi, u)
    if alone:  # the attitude law alone, on the test's fixed angles
        for k in range(n):
            phi[k], theta[k], yaw[k] = rpy_d[rows[k], 0], rpy_d[rows[k], 1], rpy_d[rows[k], 2]
    else:
        for k in range(n):
            phi[k] = np.arcsin(s_phi[k])
        law.tilt_theta_arg(phi, scratch, s_theta)
        for k in range(n):
            theta[k] = np.arcsin(s_theta[k])
    if kind == 0:
        law.pid_attitude(rpy, yaw, phi, theta, G, u)
    else:
        law.backstepping_attitude(rpy, rate, yaw, phi, theta, scratch, dt, G, inertia, started,
                                  integral_variant, W[:, _CPREV:_CPREV + 3], W[:, _R:_R + 3],
                                  W[:, _RD:_RD + 3], W[:, _RDD:_RDD + 3], integral, u)
    for k in range(n):
        i = rows[k]
        if alone:
            c = np.cos(rpy[k, 0]) * np.cos(rpy[k, 1])
            u_out[i, 0] = mg / max(c, MIN_TILT_COS)
        else:
            u_out[i, 0] = u[k, 0]
        for j in range(1, 4):
            u_out[i, j] = u[k, j]


@numba.njit(**JIT_OPTIONS)
def control_step(kind, qpos, qvel, qpos_idx, qvel_idx, speed, cmd, team, work, ref_p, ref_v,
                 ref_a, ref_yaw, rpy_d, dt, m, mg, mg_min, inertia, a, h_per_rpm, started,
                 integral_variant, full_rows, full_G, full_W, full_Wv, att_rows, att_G, att_W,
                 att_Wv, failed, active, inverse, t_min, t_max, poly, s_grid, w_grid, w_max,
                 lo_rpm, hi_rpm, counts, u_out, p_ref_out):
    """One control step of a tuning world: perfect sensing from ``qpos``/``qvel``, each row
    group's law, the envelope, the mixer, the rotor commands (clipped to [lo, hi] into
    ``cmd``); U into ``u_out`` (N, 4) and the reference position into ``p_ref_out`` (N, 3)."""
    n = qpos_idx.shape[0]
    for i in range(n):
        for j in range(3):
            team[i, _TP + j] = qpos[qpos_idx[i, j]]
            team[i, _TV + j] = qvel[qvel_idx[i, j]]
            team[i, _TW + j] = qvel[qvel_idx[i, 3 + j]]
            p_ref_out[i, j] = ref_p[i, j]
        for j in range(4):
            team[i, _TQ + j] = qpos[qpos_idx[i, 3 + j]]
    args, ang = work[0:5], work[5:8]
    ck.euler_args(team[:, _TQ:_TQ + 4], args)
    for i in range(n):  # euler_zyx's inverse functions, from the C library
        ang[0, i] = np.arctan2(args[0, i], args[2, i])
        ang[1, i] = np.arctan2(args[1, i], args[3, i])
        ang[2, i] = np.arcsin(args[4, i])
        work[8, i] = np.tan(ang[2, i])
    ck.euler_out(ang, work[8], team[:, _TW:_TW + 3], team[:, _TRPY:_TRPY + 3],
                 team[:, _TRATE:_TRATE + 3])
    if full_rows.shape[0]:
        _law_rows(kind, False, full_rows, full_G, full_W, full_Wv, team, speed, ref_p, ref_v,
                  ref_a, ref_yaw, rpy_d, dt, m, mg, mg_min, inertia, a, h_per_rpm, started,
                  integral_variant, u_out)
    if att_rows.shape[0]:
        _law_rows(kind, True, att_rows, att_G, att_W, att_Wv, team, speed, ref_p, ref_v, ref_a,
                  ref_yaw, rpy_d, dt, m, mg, mg_min, inertia, a, h_per_rpm, started,
                  integral_variant, u_out)
    for i in range(n):  # the envelope: CaseController.compute's
        d0 = team[i, _TP] - ref_p[i, 0]
        d1 = team[i, _TP + 1] - ref_p[i, 1]
        d2 = team[i, _TP + 2] - ref_p[i, 2]
        tilt = max(abs(team[i, _TRPY]), abs(team[i, _TRPY + 1]))
        if np.sqrt((d0 * d0 + d1 * d1) + d2 * d2) > ENVELOPE_M or tilt > MAX_TILT_RAD:
            failed[i] = True
        if failed[i]:
            for j in range(4):
                u_out[i, j] = 0.0
    ck.mix(u_out, active, True, inverse, t_min, t_max, poly, s_grid, w_grid, w_max, cmd, counts)
    for i in range(n):
        for j in range(4):
            if not active[i]:
                cmd[i, j] = 0.0
                u_out[i, j] = 0.0
            cmd[i, j] = min(max(cmd[i, j], lo_rpm), hi_rpm)


@numba.njit(**JIT_OPTIONS)
def log_state(qpos, qvel, qpos_idx, qvel_idx, p_out, q_out, w_out):
    """The team's position (N, 3), attitude (N, 4) and body rates (N, 3), into the rows."""
    for i in range(qpos_idx.shape[0]):
        for j in range(3):
            p_out[i, j] = qpos[qpos_idx[i, j]]
            w_out[i, j] = qvel[qvel_idx[i, 3 + j]]
        for j in range(4):
            q_out[i, j] = qpos[qpos_idx[i, 3 + j]]


class FusedFlight:
    """Flies episodes of one tuning world with :func:`control_step` (see the module docstring).

    Args:
        physics: The world's physics.
        task: Its task. Each episode (:meth:`fly`, after the task's ``initialize_episode``)
            must have perfect sensors, no obstacle sensor, no motor failures, guidance every
            control step and the fused substep kernel.
    """

    def __init__(self, physics, task) -> None:
        self.physics, self.task = physics, task
        self.cdt = task.cdt
        self.n_sub = int(round(task.cdt / physics.model.opt.timestep))
        self._log: SimpleNamespace | None = None

    def _check(self, controller: CaseController) -> None:
        task = self.task
        parts, ep = task.parts, task.episode
        problems = [
            (type(parts.sensors) is not PerfectSensors, "sensors other than perfect ones"),
            (type(parts.obstacle_sensor) is not NoObstacleSensor, "an obstacle sensor"),
            (bool(ep.failures), "motor failures"),
            (task.guidance_every != 1, "a guidance rate below the control rate"),
            (not task.fused, "the numpy substep path"),
            (not all(isinstance(c, (PIDController, BacksteppingController))
                     for c in (controller.full, controller.alone) if c is not None),
             "a controller other than pid or backstepping"),
        ]
        for bad, what in problems:
            if bad:
                raise ValueError(f"the fused tuning step does not reproduce {what}")

    def _group(self, kind: int, ctl, rows: np.ndarray, alone: bool) -> tuple[np.ndarray, ...]:
        """(rows, gain table, work matrix, vector work) of one row group, the state zeroed."""
        m = len(rows)
        if ctl is None:
            return (rows.astype(np.int64), np.zeros((1, law.BS_COLUMNS)),
                    np.zeros((0, GROUP_COLUMNS)), np.zeros((GROUP_VECTORS, 0)))
        G = ctl.gain_table if kind == LAWS["pid"] else ctl.table_for(self.cdt)
        if alone:  # numpy's attitude() does not clip the angles it is given
            G = G.copy()
            G[:, law.PID_TILT_COLUMN if kind == LAWS["pid"] else law.BS_TILT_COLUMN] = np.inf
        return (rows.astype(np.int64), np.ascontiguousarray(G, float),
                np.zeros((m, GROUP_COLUMNS)), np.zeros((GROUP_VECTORS, m)))

    def _samples(self, steps: int) -> SimpleNamespace:
        """The sample arrays, re-used from the last episode when they fit."""
        n, log = self.task.n, self._log
        if log is None or log.t_s.shape[0] != steps or log.p_W.shape[1] != n:
            log = self._log = SimpleNamespace(
                t_s=np.empty(steps), p_W=np.empty((steps, n, 3)), q_WB=np.empty((steps, n, 4)),
                w_B=np.empty((steps, n, 3)), p_ref_W=np.empty((steps, n, 3)),
                u=np.empty((steps, n, 4)))
        return log

    def fly(self, controller: CaseController, reference, steps: int) -> SimpleNamespace:
        """Flies ``steps`` control steps of the episode the task was initialised for.

        Args:
            controller: The world's :class:`~mjquad.tuning.case_control.CaseController`
                (its groups PID or backstepping controllers).
            reference: The references, a function of time only (``at(t_s)``).
            steps: Control steps to fly.

        Returns:
            The samples after each step, as the reference path's
            :class:`~mjquad.io.log.FieldLog` gives them: ``t_s`` (T,), ``p_W`` (T, N, 3),
            ``q_WB`` (T, N, 4), ``w_B`` (T, N, 3), ``p_ref_W`` (T, N, 3), ``u`` (T, N, 4).
            The arrays are re-used by the next call.

        Raises:
            ValueError: naming the first part of the episode the fused step does not
                reproduce.
        """
        self._check(controller)
        physics, task, c = self.physics, self.task, controller
        data, view, rotors = physics.data.ptr, task.view, task.rotors
        ctl = c.full or c.alone
        kind = LAWS[ctl.name]
        bs = kind == LAWS["backstepping"]
        inertia = ctl.inertia if bs else np.zeros(3)
        a = ctl.a if bs else np.zeros(3)
        h_per_rpm = ctl.h_per_rpm if bs else np.zeros(4)
        integral_variant = bool(bs and ctl.gains.variant == "integral")
        m, mg, mg_min = ctl.mass_terms
        mixer = task.mixer.kernel_args()
        n = task.n
        log = self._samples(steps)
        full = self._group(kind, c.full, c.full_rows, False)
        alone = self._group(kind, c.alone, c.att_rows, True)
        team, work = np.empty((n, TEAM_COLUMNS)), np.empty((9, n))
        counts = np.zeros(2)
        qpos_idx = np.ascontiguousarray(view.qpos_idx, np.int64)
        qvel_idx = np.ascontiguousarray(view.qvel_idx, np.int64)
        c.failed[:] = False
        action = np.zeros(0)
        for k in range(steps):
            ref = reference.at(float(data.time))
            control_step(kind, data.qpos, data.qvel, qpos_idx, qvel_idx, rotors.speed_rpm,
                         rotors.cmd_rpm, team, work, ref.p_W, ref.v_W, ref.a_W, ref.yaw_rad,
                         c.rpy_d, self.cdt, m, mg, mg_min, inertia, a, h_per_rpm, k > 0,
                         integral_variant, *full, *alone, c.failed, task.active, *mixer,
                         rotors.lo_rpm, rotors.hi_rpm, counts, log.u[k], log.p_ref_W[k])
            for _ in range(self.n_sub):
                task.before_substep(physics, action, None)
                physics.step()
            log.t_s[k] = data.time
            log_state(data.qpos, data.qvel, qpos_idx, qvel_idx, log.p_W[k], log.q_WB[k],
                      log.w_B[k])
            if data.ncon or not kernels.all_finite(data.qpos, data.qvel):
                task.check_step(physics, float(data.time), view.state_of(data))
        return log
