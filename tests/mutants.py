"""Mutation check: would the tests notice a plausible mistake in the physics or control code?

Each mutant is one small edit (a sign, a frame, an index, a constant) to one source file. For
each, this copies the project to a temporary folder, applies the edit there (the working tree
is never touched), runs the fast tests (``-m "not slow"``, stopping at the first failure; the
oracle files of :data:`FIRST` first, then the rest) and reports whether they caught it. A
mutant that survives names a gap in the tests.

Run on demand (not part of CI's default set; it takes about a minute per mutant):

    python tests/mutants.py                  # every mutant
    python tests/mutants.py --list           # names only
    python tests/mutants.py --only pid_coupling_sign yaw_in_thrust_inversion
    python tests/mutants.py --slow           # also run the flight tests for each mutant
    python tests/mutants.py --rev HEAD       # mutate the last commit, not the working tree

Exit status 0 when every mutant was killed by a failing test, 1 when some survived, 2 when a
mutant's edit no longer applies (the code it targets changed: update the list) or the tests
did not run (a collection error or crash is not a kill).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COPY = ("src", "tests", "models", "scenarios", "gains", "data", "pyproject.toml")


@dataclass(frozen=True)
class Mutant:
    """One edit: ``old`` (which must occur exactly once in ``path``) becomes ``new``."""

    name: str
    path: str
    old: str
    new: str
    why: str


MUTANTS = (
    Mutant("pid_coupling_sign", "src/mjquad/control/pid.py",
           "self.c_coupling = -scale * self.a / self.b",
           "self.c_coupling = scale * self.a / self.b",
           "sign of the FL-PD feedback-linearisation coupling term"),
    Mutant("backstepping_body_gyro_sign", "src/mjquad/control/backstepping.py",
           "f = self.a * xd[:, [1, 0, 0]] * xd[:, [2, 2, 1]]",
           "f = -self.a * xd[:, [1, 0, 0]] * xd[:, [2, 2, 1]]",
           "sign of backstepping's body-gyro coupling"),
    Mutant("backstepping_rotor_gyro_sign", "src/mjquad/control/backstepping.py",
           "f[:, 0] -= H * xd[:, 1] / self.inertia[0]",
           "f[:, 0] += H * xd[:, 1] / self.inertia[0]",
           "sign of backstepping's rotor-gyro compensation"),
    Mutant("yaw_in_thrust_inversion", "src/mjquad/control/base.py",
           "s, c = np.sin(yaw_rad), np.cos(yaw_rad)",
           "s, c = np.sin(0 * yaw_rad), np.cos(0 * yaw_rad)",
           "yaw replaced by 0 in the thrust-direction inversion"),
    Mutant("drag_frame_transposed", "src/mjquad/physics/aero.py",
           "v_B = np.matmul(v_rel_W[:, None, :], R_WB)[:, 0]  # R^T v",
           "v_B = np.matmul(R_WB, v_rel_W[:, :, None])[:, :, 0]",
           "R instead of R^T in the body-drag frame change"),
    Mutant("aero_torque_left_in_body_frame", "src/mjquad/task.py",
           "data.xfrc_applied[view.body_ids] = np.matmul(R, wrench_B).transpose(0, 2, 1)",
           "wrench_B[:, :, 1] = np.einsum('nji,nj->ni', R, wrench_B[:, :, 1])\n"
           "        data.xfrc_applied[view.body_ids] = np.matmul(R, wrench_B).transpose(0, 2, 1)",
           "the aerodynamic torque not rotated from body to world (reference path)"),
    Mutant("kernel_torque_left_in_body_frame", "src/mjquad/physics/kernels.py",
           "xfrc[b, 3 + r] = tw", "xfrc[b, 3 + r] = tau[r]",
           "the aerodynamic torque not rotated from body to world (fused kernel)"),
    Mutant("kernel_drag_frame_transposed", "src/mjquad/physics/kernels.py",
           "* R[r, j]\n", "* R[j, r]\n",
           "R instead of R^T in the fused kernel's body-drag frame change"),
    Mutant("spin_directions", "src/mjquad/physics/vehicle.py",
           "spin = [-np.sign(float(a.gear[5]))", "spin = [np.sign(float(a.gear[5]))",
           "rotor spin directions reversed"),
    Mutant("mixer_yaw_row_sign", "src/mjquad/physics/mixer.py",
           "- params.drag_ratio_m * params.spin[:, None] * a",
           "+ params.drag_ratio_m * params.spin[:, None] * a",
           "sign of the mixer's yaw row"),
    Mutant("mixer_roll_pitch_swapped", "src/mjquad/physics/mixer.py",
           "self.matrix = np.vstack([a[:, 2], moments.T])",
           "self.matrix = np.vstack([a[:, 2], moments.T[[1, 0, 2]]])",
           "the mixer's roll and pitch rows swapped"),
    Mutant("gyroscopic_term_sign", "src/mjquad/physics/aero.py",
           'tau_B -= np.einsum("ijk,nj,nk->ni", _LEVI_CIVITA, inp.w_B, h)',
           'tau_B += np.einsum("ijk,nj,nk->ni", _LEVI_CIVITA, inp.w_B, h)',
           "sign of the rotors' gyroscopic torque (reference path)"),
    Mutant("kernel_gyroscopic_term_sign", "src/mjquad/physics/kernels.py",
           "tau[0] -= wy * h[2] - wz * h[1]", "tau[0] += wy * h[2] - wz * h[1]",
           "sign of the rotors' gyroscopic torque, roll axis (fused kernel)"),
    Mutant("motor_lag_euler", "src/mjquad/physics/rotor.py",
           "self.alpha = float(np.exp(-physics_timestep_s / params.motor_time_constant_s))",
           "self.alpha = float(1.0 - physics_timestep_s / params.motor_time_constant_s)",
           "explicit Euler instead of the exact motor-lag discretisation (reference path)"),
    Mutant("kernel_motor_lag_euler", "src/mjquad/physics/kernels.py",
           "alpha=float(np.exp(-physics_timestep_s / params.motor_time_constant_s)),",
           "alpha=float(1.0 - physics_timestep_s / params.motor_time_constant_s),",
           "explicit Euler instead of the exact motor-lag discretisation (fused kernel)"),
    Mutant("ground_effect_formula", "src/mjquad/physics/aero.py",
           "self._k = (params.rotor_radius_m / 4.0) ** 2",
           "self._k = (params.rotor_radius_m / 2.0) ** 2",
           "ground effect with R/2 instead of R/4 (reference path)"),
    Mutant("kernel_ground_effect_formula", "src/mjquad/physics/kernels.py",
           "1.0 / (1.0 - ground_k / (z * z))", "1.0 / (1.0 - ground_k / z)",
           "ground effect with z instead of z^2 (fused kernel)"),
    Mutant("euler_rate_map", "src/mjquad/physics/rotations.py",
           "out[:, 1] = q * cphi - r * sphi", "out[:, 1] = q * cphi + r * sphi",
           "a sign in the body-rate to Euler-rate map"),
    # Issue 13 item 5: the reference derivatives of the backstepping laws.
    Mutant("backstepping_reference_rate_dropped", "src/mjquad/control/backstepping.py",
           "e_dot = r_d - meas.rpy_rate_radps", "e_dot = -meas.rpy_rate_radps",
           "the reference rate dropped from z2 and e_dot (the thesis's constant-reference law)"),
    Mutant("backstepping_reference_accel_dropped", "src/mjquad/control/backstepping.py",
           "v = r_dd + e - self.att_a", "v = e - self.att_a",
           "the reference acceleration dropped from the bouabdallah law"),
    Mutant("integral_reference_accel_dropped", "src/mjquad/control/backstepping.py",
           "v = r_dd + self.kp_int * e", "v = self.kp_int * e",
           "the reference acceleration dropped from the integral law"),
    Mutant("command_filter_zero_order_hold", "src/mjquad/control/command_filter.py",
           "c_dot = dc / dt_s", "c_dot = 0.0 * dc",
           "the command filter solved for a held command (saw-tooth r_dd on a ramp)"),
    Mutant("backstepping_pitch_rotor_gyro_sign", "src/mjquad/control/backstepping.py",
           "f[:, 1] += H * xd[:, 0] / self.inertia[1]",
           "f[:, 1] -= H * xd[:, 0] / self.inertia[1]",
           "sign of backstepping's rotor-gyro compensation, pitch axis"),
    # Thrust-direction inversion and collective.
    Mutant("thrust_inversion_pitch_formula", "src/mjquad/control/base.py",
           "theta = np.arcsin(clip((ux * c + uy * s) / np.cos(phi), 1.0))",
           "theta = np.arcsin(clip((ux * c - uy * s) / np.cos(phi), 1.0))",
           "a sign in the pitch of the thrust-direction inversion"),
    Mutant("collective_without_tilt", "src/mjquad/control/base.py",
           "    return f_z / c\n", "    return f_z + 0.0 * c\n",
           "the collective thrust not divided by cos(phi) cos(theta) (SEED eq 71)"),
    # Rotor reaction torque and body drag constant.
    Mutant("rotor_reaction_sign", "src/mjquad/physics/aero.py",
           "tau_B -= inp.speed_rate_rpmps @ self.axis_spin",
           "tau_B += inp.speed_rate_rpmps @ self.axis_spin",
           "sign of the rotors' reaction torque to their acceleration (reference path)"),
    Mutant("kernel_rotor_reaction_sign", "src/mjquad/physics/kernels.py",
           "tau[j] -= rate * axis_spin[k, j]", "tau[j] += rate * axis_spin[k, j]",
           "sign of the rotors' reaction torque to their acceleration (fused kernel)"),
    Mutant("body_drag_constant", "src/mjquad/physics/aero.py",
           "self.coef = 0.5 * air_density_kgpm3", "self.coef = 1.0 * air_density_kgpm3",
           "the body drag without its 1/2"),
    # Issue 13 item 2: the saturation counters count before the clamp.
    Mutant("speed_saturations_after_the_clamp", "src/mjquad/task.py",
           "self.rotors.speed_saturations += self.mixer.last_rotor_saturations",
           "self.rotors.speed_saturations += 0 * self.mixer.last_rotor_saturations",
           "rotor-speed saturations counted after the mixer's clamp (always 0)"),
    # Issue 11: the compiled control step (control/kernel.py, physics/compiled.py) repeats the
    # numpy laws above; each twin is the same mistake in the kernel.
    Mutant("kernel_pid_coupling_sign", "src/mjquad/control/kernel.py",
           "u[i, 1] = G[g, 14] * x0 + G[g, 17] * (x1 * x2)",
           "u[i, 1] = G[g, 14] * x0 - G[g, 17] * (x1 * x2)",
           "sign of the FL-PD coupling term, roll axis (compiled)"),
    Mutant("kernel_pid_integral_band_ignored", "src/mjquad/control/kernel.py",
           "(e_p if abs(e_p) < G[g, 12] else 0.0)", "e_p",
           "the PID integrates outside its anti-windup band (compiled)"),
    Mutant("kernel_yaw_in_thrust_inversion", "src/mjquad/control/kernel.py",
           "s, c = np.sin(yaw), np.cos(yaw)", "s, c = np.sin(0 * yaw), np.cos(0 * yaw)",
           "yaw replaced by 0 in the thrust-direction inversion (compiled)"),
    Mutant("kernel_thrust_inversion_pitch_formula", "src/mjquad/control/kernel.py",
           "clip((ux * c + uy * s) / np.cos(phi[i])", "clip((ux * c - uy * s) / np.cos(phi[i])",
           "a sign in the pitch of the thrust-direction inversion (compiled)"),
    Mutant("kernel_collective_without_tilt", "src/mjquad/control/kernel.py",
           "    return f_z / c\n", "    return f_z + 0.0 * c\n",
           "the collective thrust not divided by cos(phi) cos(theta) (compiled)"),
    Mutant("kernel_backstepping_body_gyro_sign", "src/mjquad/control/kernel.py",
           "f = a[0] * x1 * x2", "f = -a[0] * x1 * x2",
           "sign of backstepping's body-gyro coupling, roll axis (compiled)"),
    Mutant("kernel_backstepping_rotor_gyro_sign", "src/mjquad/control/kernel.py",
           "f -= H * x1 / inertia[0]", "f += H * x1 / inertia[0]",
           "sign of backstepping's rotor-gyro compensation, roll axis (compiled)"),
    Mutant("kernel_backstepping_pitch_rotor_gyro_sign", "src/mjquad/control/kernel.py",
           "f += H * x0 / inertia[1]", "f -= H * x0 / inertia[1]",
           "sign of backstepping's rotor-gyro compensation, pitch axis (compiled)"),
    Mutant("kernel_backstepping_reference_rate_dropped", "src/mjquad/control/kernel.py",
           "e_dot = r_d[i, j] - rate[i, j]", "e_dot = -rate[i, j]",
           "the reference rate dropped from z2 and e_dot (compiled)"),
    Mutant("kernel_backstepping_reference_accel_dropped", "src/mjquad/control/kernel.py",
           "v = r_dd[i, j] + e - aa", "v = e - aa",
           "the reference acceleration dropped from the bouabdallah law (compiled)"),
    Mutant("kernel_integral_reference_accel_dropped", "src/mjquad/control/kernel.py",
           "v = r_dd[i, j] + G[g, 13 + j] * e", "v = G[g, 13 + j] * e",
           "the reference acceleration dropped from the integral law (compiled)"),
    Mutant("kernel_command_filter_zero_order_hold", "src/mjquad/control/kernel.py",
           "c_dot = dc / dt\n", "c_dot = 0.0 * dc\n",
           "the command filter solved for a held command (compiled)"),
    Mutant("kernel_euler_rate_map", "src/mjquad/physics/compiled.py",
           "rates[i, 1] = q * cphi - r * sphi", "rates[i, 1] = q * cphi + r * sphi",
           "a sign in the body-rate to Euler-rate map (compiled sensors)"),
    Mutant("kernel_mixer_roll_pitch_unscaled", "src/mjquad/physics/compiled.py",
           "base[r] = base[r] + k * rp[r]", "base[r] = base[r] + rp[r]",
           "the saturating mixer keeps all of roll/pitch (compiled)"),
    Mutant("kernel_mixer_rotor_saturations_uncounted", "src/mjquad/physics/compiled.py",
           "rotor_sat += outside", "rotor_sat += 0",
           "the mixer's out-of-range rotor commands not counted (compiled)"),
)

#: Test files tried first (the oracles most mutants fail), so a killed mutant is found fast;
#: the rest of the fast set runs only when these pass.
FIRST = ("tests/test_control_kernel.py", "tests/test_oracles.py", "tests/test_wrench.py",
         "tests/test_yaw_flight.py", "tests/test_reference_tracking.py", "tests/test_coupling.py",
         "tests/test_mixer.py", "tests/test_physics.py", "tests/test_kernels.py",
         "tests/test_control.py")


def _copy_project(dest: Path, rev: str | None) -> None:
    if rev is not None:  # a committed tree, untouched by work in progress
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
        return
    for name in COPY:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns(
                "__pycache__", "*.pyc", ".pytest_cache", "golden"))
        else:
            shutil.copy2(src, dest / name)
    (dest / "tests" / "golden").mkdir(exist_ok=True)
    for f in (ROOT / "tests" / "golden").glob("*"):
        shutil.copy2(f, dest / "tests" / "golden" / f.name)


def run(mutant: Mutant, *, slow: bool, rev: str | None = None) -> tuple[str, float, str]:
    """(``killed`` | ``survived`` | ``stale``, seconds, the first failing test or a reason)."""
    with tempfile.TemporaryDirectory(prefix=f"mutant-{mutant.name}-") as tmp:
        dest = Path(tmp)
        _copy_project(dest, rev)
        target = dest / mutant.path
        text = target.read_text()
        if text.count(mutant.old) != 1:
            return "stale", 0.0, f"{mutant.path}: expected 1 match, found {text.count(mutant.old)}"
        target.write_text(text.replace(mutant.old, mutant.new))
        env = dict(os.environ, PYTHONPATH=f"{dest / 'src'}{os.pathsep}{dest}",
                   MUJOCO_GL="disable", NUMBA_CACHE_DIR=str(dest / ".numba"))
        first = [f for f in FIRST if (dest / f).exists()]
        base = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                "--no-header", "-rfE"] + ([] if slow else ["-m", "not slow"])
        t0 = time.perf_counter()
        r = None
        for args in (first, ["tests"] + [f"--ignore={f}" for f in first]):
            r = subprocess.run(base + args, cwd=dest, env=env, capture_output=True, text=True)
            if r.returncode != 0:
                break
        wall = time.perf_counter() - t0
        failed = [line for line in r.stdout.splitlines()
                  if line.startswith(("FAILED", "ERROR"))]
        if r.returncode == 0:
            return "survived", wall, ""
        if r.returncode == 1 and failed and failed[0].startswith("FAILED"):
            return "killed", wall, failed[0][7:]
        # Not a test failure (collection error, crash): say what happened.
        tail = " | ".join((r.stdout + r.stderr).strip().splitlines()[-3:])
        return "error", wall, f"pytest exit {r.returncode}: {tail[:300]}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", help="mutant names")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--slow", action="store_true", help="run the flight tests too")
    ap.add_argument("--rev", help="mutate this commit (e.g. HEAD) instead of the working tree")
    args = ap.parse_args()
    chosen = [m for m in MUTANTS if not args.only or m.name in args.only]
    if args.only and len(chosen) != len(set(args.only)):
        unknown = set(args.only) - {m.name for m in MUTANTS}
        print(f"unknown mutant(s): {', '.join(sorted(unknown))}", file=sys.stderr)
        return 2
    if args.list:
        for m in chosen:
            print(f"{m.name:<36} {m.path:<36} {m.why}")
        return 0
    status, wall, detail = run(Mutant("baseline", "pyproject.toml", "[project]", "[project]",
                                      "no edit"), slow=args.slow, rev=args.rev)
    if status != "survived":
        print(f"the unmutated project fails its own tests ({detail}); fix that first",
              file=sys.stderr)
        return 2
    print(f"baseline  unmutated project passes ({wall:.1f} s)", flush=True)
    survivors, stale = [], []
    for m in chosen:
        status, wall, detail = run(m, slow=args.slow, rev=args.rev)
        print(f"{status:<9} {m.name:<36} {wall:6.1f} s  {detail}", flush=True)
        if status == "survived":
            survivors.append(m)
        elif status in ("stale", "error"):
            stale.append(m)
    print(f"{len(chosen) - len(survivors) - len(stale)} killed, {len(survivors)} survived, "
          f"{len(stale)} stale or in error")
    for m in survivors:
        print(f"  survivor: {m.name} ({m.path}): {m.why}")
    return 2 if stale else (1 if survivors else 0)


if __name__ == "__main__":
    sys.exit(main())
