"""LeanPhysics steps exactly as dm_control's mjcf.Physics does, warnings included."""

from __future__ import annotations

import numpy as np
import pytest
from dm_control import mjcf
from dm_control.rl import control

from mjquad.physics.stepping import LeanPhysics

# A free box falling onto a plane, a hinge with a motor: contacts, actuation and both
# position- and velocity-dependent fields change every step.
XML = """
<mujoco>
  <option timestep="0.002" integrator="{integrator}"/>
  <worldbody>
    <geom type="plane" size="5 5 .1"/>
    <body pos="0 0 .3" euler="10 20 30">
      <freejoint/>
      <geom type="box" size=".1 .05 .03" mass="1"/>
      <body pos=".1 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0" damping=".01"/>
        <geom type="capsule" fromto="0 0 0 .2 0 0" size=".02"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="hinge" gear="1"/></actuator>
</mujoco>
"""


def _pair(integrator: str = "Euler") -> tuple[mjcf.Physics, LeanPhysics]:
    root = mjcf.from_xml_string(XML.format(integrator=integrator))
    return mjcf.Physics.from_mjcf_model(root), LeanPhysics.from_mjcf_model(root)


def _state(physics: mjcf.Physics) -> np.ndarray:
    d = physics.data
    return np.concatenate([[d.time], d.qpos, d.qvel, d.qacc, d.xpos.ravel(), d.cvel.ravel(),
                           d.actuator_force, [d.ncon]])


@pytest.mark.parametrize("integrator", ["Euler", "implicitfast", "RK4"])
@pytest.mark.parametrize("nstep", [1, 3])
def test_steps_are_bit_identical_to_mjcf_physics(integrator, nstep):
    base, lean = _pair(integrator)
    rng = np.random.default_rng(0)
    for _ in range(400 // nstep):  # through the fall, the impact and resting contact
        u = rng.uniform(-0.2, 0.2)
        base.data.ctrl[:] = lean.data.ctrl[:] = u
        base.step(nstep)
        lean.step(nstep)
    assert lean.data.ncon > 0  # the box came to rest on the plane
    np.testing.assert_array_equal(_state(lean), _state(base))


def test_non_legacy_step_is_the_base_class_step():
    base, lean = _pair()
    base.legacy_step = lean.legacy_step = False
    for _ in range(50):
        base.step()
        lean.step()
    np.testing.assert_array_equal(_state(lean), _state(base))


def _poison(physics: mjcf.Physics) -> None:
    physics.data.qvel[0] = np.inf  # MuJoCo resets the state and raises a mjWARN_BADQ* counter


def test_a_warning_in_the_step_raises_the_same_physics_error():
    base, lean = _pair()
    messages = []
    for physics in (base, lean):
        physics.step()
        _poison(physics)
        with pytest.raises(control.PhysicsError) as err:
            physics.step()
        messages.append(str(err.value))
    assert messages[0] == messages[1]
    assert messages[1].startswith("Physics state is invalid. Warning(s) raised: mjWARN_BADQ")


def test_counters_already_raised_do_not_raise_again():
    """As in the base class, only a counter that grows in this step is reported."""
    base, lean = _pair()
    for physics in (base, lean):
        _poison(physics)
        with physics.suppress_physics_errors():
            physics.step()  # raises the counter (logged, not raised)
        assert physics.data.warning.number.sum() == 1
        for _ in range(5):
            physics.step()  # counters stay non-zero but do not grow: no error
    np.testing.assert_array_equal(_state(lean), _state(base))


def test_a_warning_inside_suppress_physics_errors_is_logged(caplog):
    _, lean = _pair()
    _poison(lean)
    with lean.suppress_physics_errors():
        lean.step()
    assert any("Warning(s) raised: mjWARN_BADQ" in r.getMessage() for r in caplog.records)


def test_copies_and_reloads_bind_their_own_data():
    base, lean = _pair()
    for _ in range(20):
        base.step()
        lean.step()
    twin = lean.copy(share_model=True)
    assert isinstance(twin, LeanPhysics)
    for _ in range(30):
        twin.step()
        base.step()
    np.testing.assert_array_equal(_state(twin), _state(base))
    assert lean.data.time == pytest.approx(20 * 0.002)  # the original did not move


def test_free_releases_the_native_data_as_the_base_class_does():
    import gc
    import weakref

    for physics in _pair():
        ref = weakref.ref(physics.data.ptr)
        physics.free()
        gc.collect()
        assert ref() is None, type(physics).__name__
        with pytest.raises(AttributeError):
            physics.step()
