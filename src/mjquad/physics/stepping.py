"""LeanPhysics: dm_control's mjcf.Physics with a cheaper single step.

composer's Environment calls ``physics.step()`` once per physics step. dm_control's step wraps
MuJoCo's ``mj_step2`` + ``mj_step1`` (its "legacy" step, which keeps the position- and
velocity-dependent fields in sync with ``qpos`` and ``qvel``) in a generator context manager
that copies and compares MuJoCo's warning counters around the call, and reaches the model and
data through several Python properties: about 4.5 µs per step on top of MuJoCo's own 1.5 µs for
one drone (see ``benchmarks/bench_loop.py``).

:class:`LeanPhysics` takes the same MuJoCo calls, in the same order, on the raw structs bound
once per data object, and checks the warning counters as bytes. When every counter is zero
before the step (always, unless a warning has already been raised this episode), a counter
that is non-zero after it is exactly a counter that grew, so the check is the base class's.
Any other case (``nstep > 1``, the non-legacy step, counters already non-zero, RK4) goes to
the base class unchanged. The state after a step is bit-identical to the base class's.
"""

from __future__ import annotations

import mujoco
import numpy as np
from absl import logging
from dm_control import mjcf
from dm_control.rl import control

#: Names of MuJoCo's warning counters, in ``mjData.warning`` order.
WARNING_NAMES = tuple(mujoco.mjtWarning.__members__)[:mujoco.mjtWarning.mjNWARNING.value]
_RK4 = mujoco.mjtIntegrator.mjINT_RK4.value


class LeanPhysics(mjcf.Physics):
    """mjcf.Physics whose ``step()`` costs about one microsecond of Python, same results."""

    def _reload_from_data(self, data) -> None:
        super()._reload_from_data(data)
        self._lean_m = self.model.ptr
        self._lean_d = data.ptr
        self._lean_warnings = data.ptr.warning.number  # a view of the (mjNWARNING,) counters
        self._lean_clean = bytes(self._lean_warnings.nbytes)

    def free(self) -> None:
        """As ``mjcf.Physics.free``; the raw structs bound here are released too."""
        for name in ("_lean_m", "_lean_d", "_lean_warnings"):
            self.__dict__.pop(name, None)
        super().free()

    def step(self, nstep: int = 1) -> None:
        """Advances the physics by ``nstep`` steps, as ``mjcf.Physics.step`` does.

        Raises:
            dm_control.rl.control.PhysicsError: if MuJoCo raised a warning during the step
                (logged instead inside ``suppress_physics_errors``), as the base class.
        """
        warnings, m, d = self._lean_warnings, self._lean_m, self._lean_d
        if (nstep != 1 or not self.legacy_step or m.opt.integrator == _RK4
                or warnings.tobytes() != self._lean_clean):
            super().step(nstep)
            return
        mujoco.mj_step2(m, d)
        mujoco.mj_step1(m, d)
        if warnings.tobytes() != self._lean_clean:
            self._report(np.asarray(warnings) > 0)

    def _report(self, new: np.ndarray) -> None:
        """Raises (or logs, inside ``suppress_physics_errors``) the warnings flagged in ``new``,
        with the base class's message."""
        names = ", ".join(n for n, flag in zip(WARNING_NAMES, new, strict=True) if flag)
        message = f"Physics state is invalid. Warning(s) raised: {names}"
        if self._warnings_cause_exception:
            raise control.PhysicsError(message)
        logging.warning(message)
