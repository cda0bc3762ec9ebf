"""The fused per-physics-step kernel gives the numpy reference path's numbers to 1e-12."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjquad.physics import kernels
from mjquad.physics.aero import AeroComponent
from mjquad.physics.wind import ConstantWind
from tests.util import air_state, make_env

FULL = ("ground_effect", "body_drag", "rotor_inertia")


def _pair(effects, linear, seed):
    rng = np.random.default_rng(seed)
    n = 6
    p = rng.uniform(-5, 5, (n, 3))
    p[:, 2] = rng.uniform(0.05, 3.0, n)  # some rotors deep in ground effect
    state = air_state(p, rpy=rng.uniform(-0.6, 0.6, (n, 3)), v_W=rng.uniform(-4, 4, (n, 3)),
                      w_B=rng.uniform(-3, 3, (n, 3)))
    speeds = rng.uniform(500, 6800, (n, 4))
    speeds[0, 0] = 6850.0  # at the top of the range: thrust may clip in ground effect
    cmd = rng.uniform(0, 7500, (n, 4))  # some outside the range: clipped and counted
    out = []
    for fused in (False, True):
        env, task = make_env(state, effects=effects, linear=linear, fused=fused,
                             wind=ConstantWind(3.0, (1.0, -2.0, 0.5)))
        mujoco.mj_forward(env.physics.model.ptr, env.physics.data.ptr)
        task.rotors.reset(speeds)
        task.rotors.command(cmd)
        task.before_substep(env.physics, None, None)
        drag = next((c.last_force_B for c in task.parts.aero if c.last_force_B is not None),
                    None)
        out.append({"ctrl": env.physics.data.ctrl.copy(),
                    "xfrc": env.physics.data.xfrc_applied.copy(),
                    "thrust": task.thrust_n.copy(), "speed": task.rotors.speed_rpm.copy(),
                    "drag": None if drag is None else drag.copy(),
                    "sat": (task.rotors.speed_saturations, task.rotors.thrust_saturations)})
    return out


@pytest.mark.parametrize("linear", [True, False])
@pytest.mark.parametrize("effects", [FULL, (), ("ground_effect",), ("body_drag",),
                                     ("rotor_inertia",)])
@pytest.mark.parametrize("seed", [0, 1])
def test_kernel_equals_the_reference_path(effects, linear, seed):
    ref, fused = _pair(effects, linear, seed)
    for key in ("ctrl", "xfrc", "thrust", "speed"):
        np.testing.assert_allclose(fused[key], ref[key], rtol=1e-12, atol=1e-12, err_msg=key)
    assert fused["sat"] == ref["sat"]
    if ref["drag"] is not None:
        np.testing.assert_allclose(fused["drag"], ref["drag"], rtol=1e-12, atol=1e-12)
    assert np.abs(ref["xfrc"]).max() > 0 or not linear


def test_an_unknown_component_runs_the_reference_path():
    class Extra(AeroComponent):
        name = "extra"

    env, task = make_env(air_state([[0, 0, 5.0]]), effects=FULL)
    assert kernels.plan(task.params, (*task.parts.aero, Extra()), np.zeros((4, 3)), True,
                        0.005) is None
    assert kernels.plan(task.params, task.parts.aero, np.zeros((4, 3)), True, 0.005) is not None
