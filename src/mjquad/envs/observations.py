"""What an agent observes: the measurement its controller would see, and its reference.

Two part wrappers make that exact without a second simulation:

* :class:`ObservedSensors` wraps the scenario's sensors. The environment asks for the
  measurement after each step (:meth:`ObservedSensors.observe`); the task's next control step
  then receives that same measurement instead of drawing a new one, so the agent sees exactly
  what the controller path would see (noise, gyro-integrated attitude), and every sensor draw
  happens once, in the same order as in ``mjquad simulate``.
* :class:`RecordedReference` wraps the team's reference source (mission, formation, radio,
  avoidance) and keeps the reference of the last control step. The target in an observation is
  therefore the reference the team logic issued one control step earlier (before the first step:
  the start positions at the mission altitude, which is where the leader-follower logic starts
  its references).

One drone's observation block is :data:`FIELDS` in order (:data:`OWN_DIM` = 23 values).
"""

from __future__ import annotations

import numpy as np

from mjquad.control.base import wrap_angle
from mjquad.physics.sensors import MeasurementSensor
from mjquad.state import Measurement, Reference, TeamState
from mjquad.team.reference import ReferenceSource, WrappedReference

#: One drone's observation: (name, width, bound). Bounds are symmetric except the rotor speeds.
FIELDS: tuple[tuple[str, int, float], ...] = (
    ("p_W", 3, 2000.0),              # measured position, world frame, m
    ("v_W", 3, 100.0),               # velocity, world frame, m/s
    ("rpy_rad", 3, np.pi),           # roll, pitch, yaw (estimated where the gyro integrates)
    ("w_B", 3, 100.0),               # gyro: body angular velocity, rad/s
    ("rotor_speed_rpm", 4, np.nan),  # rotor speeds, RPM, in the model's speed range
    ("target_offset_W", 3, 4000.0),  # reference position minus measured position, m
    ("target_v_W", 3, 100.0),        # reference velocity, m/s
    ("yaw_error_rad", 1, np.pi),     # reference yaw minus measured yaw, wrapped, rad
)
OWN_DIM = sum(w for _, w, _ in FIELDS)


def own_bounds(speed_range_rpm: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Low and high bounds of one drone's block, (OWN_DIM,) each."""
    lo, hi = [], []
    for name, width, bound in FIELDS:
        if name == "rotor_speed_rpm":
            lo += [speed_range_rpm[0]] * width
            hi += [speed_range_rpm[1]] * width
        else:
            lo += [-bound] * width
            hi += [bound] * width
    return np.array(lo), np.array(hi)


def own_block(meas: Measurement, ref: Reference) -> np.ndarray:
    """The team's observation blocks, (N, OWN_DIM), in :data:`FIELDS` order."""
    yaw_err = wrap_angle(ref.yaw_rad - meas.rpy_rad[:, 2])
    return np.concatenate([meas.p_W, meas.v_W, meas.rpy_rad, meas.w_B, meas.rotor_speed_rpm,
                           ref.p_W - meas.p_W, ref.v_W, yaw_err[:, None]], axis=1)


def first_outside(block: np.ndarray, low: np.ndarray, high: np.ndarray) -> str:
    """``drone i: field = value`` for the first value of (N, OWN_DIM) blocks outside the box
    (or not finite); empty if every value is inside."""
    bad = ~((block >= low) & (block <= high))
    if not bad.any():
        return ""
    i, k = (int(x[0]) for x in np.nonzero(bad))
    start = 0
    for name, width, _ in FIELDS:
        if k < start + width:
            part = f"{name}[{k - start}]" if width > 1 else name
            return f"drone {i}: {part} = {block[i, k]:.6g} (bounds {low[k]:g} .. {high[k]:g})"
        start += width
    raise AssertionError("unreachable: k indexes a field")


def split(block: np.ndarray) -> dict[str, np.ndarray]:
    """(..., OWN_DIM) blocks -> named fields (..., width); ``yaw_error_rad`` is (...)."""
    out, k = {}, 0
    for name, width, _ in FIELDS:
        part = block[..., k:k + width]
        out[name] = part[..., 0] if width == 1 else part
        k += width
    return out


class ObservedSensors(MeasurementSensor):
    """Wraps a sensor so that the environment's observation is the next step's measurement.

    Args:
        inner: The scenario's sensors.
    """

    def __init__(self, inner: MeasurementSensor) -> None:
        self.inner = inner
        self.pending: Measurement | None = None

    def reset(self, rng: np.random.Generator, state: TeamState) -> None:
        self.inner.reset(rng, state)
        self.pending = None

    def measure(self, state: TeamState, rotor_speed_rpm: np.ndarray) -> Measurement:
        """The pending observation if the environment took one, else a fresh measurement."""
        if self.pending is not None:
            meas, self.pending = self.pending, None
            return meas
        return self.inner.measure(state, rotor_speed_rpm)

    def observe(self, state: TeamState, rotor_speed_rpm: np.ndarray) -> Measurement:
        """The measurement of the state now; the task's next control step receives it."""
        if self.pending is None:
            self.pending = self.inner.measure(state, rotor_speed_rpm)
        return self.pending


class RecordedReference(WrappedReference):
    """Wraps a reference source and keeps the references it issued last.

    Args:
        inner: The team's reference source.
        altitude_m: Mission altitude: the targets before the first step are the start
            positions at this height.
        yaw_rad: Mission heading, the yaw target before the first step, rad.
    """

    def __init__(self, inner: ReferenceSource, altitude_m: float, yaw_rad: float) -> None:
        super().__init__(inner)
        self.altitude_m = float(altitude_m)
        self.yaw_rad = float(yaw_rad)
        self.last: Reference | None = None

    def reset(self, rng: np.random.Generator, state: TeamState) -> None:
        self.inner.reset(rng, state)
        p = np.array(state.p_W, dtype=float)
        p[:, 2] = self.altitude_m
        self.last = Reference.hold(p, np.full(p.shape[0], self.yaw_rad))

    def __call__(self, t_s: float, state: TeamState, active: np.ndarray) -> Reference:
        self.last = self.inner(t_s, state, active)
        return self.last
