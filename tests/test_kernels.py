"""The fused per-physics-step kernel gives the numpy reference path's numbers to 1e-12."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjquad.physics import kernels
from mjquad.physics.aero import AeroComponent, RotorAero
from mjquad.physics.wind import ConstantWind
from tests.test_rotor_aero import BEM_TERMS, env_with
from tests.util import air_state

FULL = ("ground_effect", "body_drag", "rotor_inertia")


def _pair(effects, linear, seed, terms=()):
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
        env, task = env_with(state, effects=effects, terms=terms, linear=linear, fused=fused,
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


def _cases():
    """Every standard component alone and all together, both transmissions, two random
    states; each rotor-aerodynamics term alone once (and with the ground factor)."""
    cases = [(e, (), lin, seed) for e in (FULL, (), ("ground_effect",), ("body_drag",),
                                          ("rotor_inertia",))
             for lin in (True, False) for seed in (0, 1)]
    cases += [(FULL, BEM_TERMS, lin, seed) for lin in (True, False) for seed in (0, 1)]
    cases += [((), t, True, 0) for t in (BEM_TERMS, *((t,) for t in BEM_TERMS))]
    cases += [(("ground_effect",), ("thrust",), True, 0)]
    return [pytest.param(*c, id=f"{'+'.join(c[0]) or 'none'}/rotor:{'+'.join(c[1]) or 'off'}/"
                         f"{'linear' if c[2] else 'site'}/seed{c[3]}") for c in cases]


@pytest.mark.parametrize("effects, terms, linear, seed", _cases())
def test_kernel_equals_the_reference_path(effects, terms, linear, seed):
    ref, fused = _pair(effects, linear, seed, terms)
    for key in ("ctrl", "xfrc", "thrust", "speed"):
        np.testing.assert_allclose(fused[key], ref[key], rtol=1e-12, atol=1e-12, err_msg=key)
    assert fused["sat"] == ref["sat"]
    if ref["drag"] is not None:
        np.testing.assert_allclose(fused["drag"], ref["drag"], rtol=1e-12, atol=1e-12)
    assert np.abs(ref["xfrc"]).max() > 0 or not linear


def test_an_unknown_component_runs_the_reference_path():
    class Extra(AeroComponent):
        name = "extra"

    env, task = env_with(air_state([[0, 0, 5.0]]), effects=FULL, terms=BEM_TERMS)
    aero = task.parts.aero
    assert kernels.plan(task.params, (*aero, Extra()), np.zeros((4, 3)), True, 0.005) is None
    assert kernels.plan(task.params, aero, np.zeros((4, 3)), True, 0.005) is not None
    # The kernel multiplies the ground factor before the inflow factor, as the task does in
    # the components' order; another order runs the reference path.
    assert kernels.plan(task.params, aero[::-1], np.zeros((4, 3)), True, 0.005) is None


def test_the_kernels_rotor_loads_equal_bem_on_every_inflow_branch():
    """Scalar kernel vs vectorised :mod:`bem` over speeds and hub velocities that reach the
    normal, windmill-brake and stalled (no thrust) solutions."""
    from mjquad.physics import bem
    from mjquad.physics.vehicle import shipped_params

    p = shipped_params()
    blade = bem.Blade.of(p, 1.293)
    k = kernels.plan(p, (RotorAero(p, air_density_kgpm3=1.293),), np.zeros((4, 3)), True, 0.005)
    rng = np.random.default_rng(11)
    n = 500
    rpm = rng.uniform(100.0, 6850.0, (n, 4))
    v = rng.uniform(-12.0, 12.0, (n, 4, 3))
    ref = bem.rotor_loads(blade, p, rpm, v)
    assert np.any(ref.thrust_ratio == 0.0) and np.any(ref.inflow_ratio < 0.0)
    assert kernels.CONVERGED == bem.CONVERGED  # numba bakes the kernel's copy in
    out = np.empty(8)
    for i in range(n):
        for r in range(4):
            kernels.rotor_loads_one(ref.static_thrust_n[i, r], rpm[i, r], v[i, r],
                                    k.rotor_axis_B[r], k.spin[r], k.blade, k.bem_iterations,
                                    out)
            got = [out[0], out[1], *out[2:5], *out[5:8]]
            want = [ref.thrust_ratio[i, r], ref.torque_ratio[i, r], *ref.hub_force_B[i, r],
                    *ref.rolling_moment_B[i, r]]
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("n", [1, 5, 40])
def test_body_to_world_is_the_rotation_of_each_body(n):
    """R_WB f_B from MuJoCo's xmat rows, against einsum to rounding (3 products summed)."""
    rng = np.random.default_rng(n)
    q = rng.standard_normal((n + 2, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    xmat = np.empty((n + 2, 9))
    for b in range(n + 2):
        mujoco.mju_quat2Mat(xmat[b], q[b])
    body_ids = rng.permutation(n + 2)[:n].astype(np.int64)
    f_B = rng.uniform(-3, 3, (n, 3))
    out = np.empty((n, 3))
    kernels.body_to_world(xmat, body_ids, f_B, out)
    expect = np.einsum("nij,nj->ni", xmat[body_ids].reshape(n, 3, 3), f_B)
    np.testing.assert_allclose(out, expect, rtol=0, atol=4 * np.finfo(float).eps * 3 * 3)
    # A rotation keeps lengths.
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), np.linalg.norm(f_B, axis=1),
                               rtol=1e-14)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", ["a", "b"])
def test_all_finite_finds_any_non_finite_element(bad, where):
    a, b = np.zeros(7), np.full(6, 1e308)  # huge but finite: a sum would overflow
    assert kernels.all_finite(a, b)
    (a if where == "a" else b)[3] = bad
    assert not kernels.all_finite(a, b)


def test_only_fields_that_keep_the_zero_call_count_as_still_air():
    from mjquad.physics.turbulence import DrydenTurbulence
    from mjquad.physics.wind import GustWind, StillAir, WindField

    assert StillAir().still and WindField().still
    assert not ConstantWind(2.0, (1, 0, 0)).still
    assert not GustWind(2.0, (0, 0, 1), period_s=2.0, duration_s=1.0).still
    assert DrydenTurbulence.__call__ is not WindField.__call__  # (built from a scenario)


def test_only_resting_passes_exactly_the_contacts_the_end_of_step_check_ignores():
    """kernels.only_resting lets the contact check return early only when every contact is
    a motors-off drone on the floor, a drone's geoms with each other, or no drone at all."""
    floor, post = 0, 9  # geom ids: the floor, an obstacle
    geom_drone = np.array([-1, 0, 0, 1, 1, 2, -1, -1, -1, -1])  # geoms 1-2: drone 0, ...
    active = np.array([False, True, False])

    def resting(*pairs):
        g = np.array(pairs, np.int32).reshape(-1, 2)
        return kernels.only_resting(g[:, 0], g[:, 1], geom_drone, active, floor)

    assert resting()  # no contact
    assert resting((1, floor), (floor, 2), (5, floor))  # drones 0 and 2, motors off, on floor
    assert resting((1, 2))  # one drone's own geoms
    assert resting((post, floor))  # no drone in it
    assert not resting((1, floor), (3, floor))  # drone 1 is still flying
    assert not resting((1, 5))  # two drones touch
    assert not resting((post, 5))  # a drone hit an obstacle
