"""A streamed run: samples go, a block at a time, to the metrics, the recording and a
bounded, decimated trajectory; nothing that grows with N x T stays in memory.

:class:`StreamLog` is a sample log for :class:`~mjquad.task.TeamTask` (same ``append`` and
``freeze`` as :class:`~mjquad.io.log.TrajectoryLog`). Every control step is copied into a
block of :attr:`StreamLog.block_steps` rows; a full block is measured at full rate by a
:class:`~mjquad.io.accumulate.MetricsAccumulator`, written to the ``.rrd`` by a
:class:`~mjquad.io.recording.Recorder` (poses and series at the recording rate, activity
changes exact) and thinned into a :class:`Decimated` trajectory of at most a fixed number of
samples (every 2^k-th control step; short runs keep every step).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mjquad.io.accumulate import MetricsAccumulator
from mjquad.io.log import field_layout, write_sample
from mjquad.io.recording import Recorder, recording_id_of
from mjquad.io.result import Result, Route, Trajectory
from mjquad.io.scenario import Scenario
from mjquad.physics.rotor import RotorBank
from mjquad.state import Reference, TeamState

#: Default recording rate of poses and time series, Hz.
DEFAULT_RATE_HZ = 25.0
#: Default memory for the decimated trajectory a streamed Result carries, bytes.
TRAJECTORY_BUDGET_BYTES = 64 * 2**20
#: Memory for one block of samples, bytes (the block also has a 16 to 256 row clamp).
BLOCK_BUDGET_BYTES = 16 * 2**20
#: Obstacle-sensor hit points a streamed Result keeps (all of them go to the recording).
SENSED_POINTS_KEPT = 200_000


@dataclass(frozen=True)
class StreamConfig:
    """How a run is streamed.

    Attributes:
        rrd_path: The rerun recording to write while the run goes, or None for none.
        rate_hz: Recording rate of poses and time series, Hz (rounded to a whole number of
            control steps; events and activity changes are exact).
        trajectory_budget_bytes: Memory for the decimated trajectory in the Result.
        application_id: Rerun application id.
    """

    rrd_path: Path | None = None
    rate_hz: float = DEFAULT_RATE_HZ
    trajectory_budget_bytes: int = TRAJECTORY_BUDGET_BYTES
    application_id: str = "mjquad"

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError(f"recording rate_hz must be > 0, got {self.rate_hz!r}")
        if not self.trajectory_budget_bytes > 0:
            raise ValueError(f"trajectory_budget_bytes must be > 0, got "
                             f"{self.trajectory_budget_bytes!r}")


def sample_bytes(n_drones: int) -> int:
    """Bytes of one sample of every Trajectory field for N drones."""
    return sum(int(np.prod(shape)) * np.dtype(dt).itemsize
               for shape, dt in field_layout(n_drones).values())


class Decimated:
    """At most ``max_samples`` samples: every ``stride``-th control step, the stride doubling
    (and every other kept sample dropped) whenever the buffer fills.

    Args:
        n_drones: Team size N.
        max_samples: Capacity (>= 2).
    """

    def __init__(self, n_drones: int, max_samples: int) -> None:
        if max_samples < 2:
            raise ValueError(f"max_samples must be >= 2, got {max_samples}")
        self.layout = field_layout(n_drones)
        self.capacity = int(max_samples)
        self.arrays = {k: np.empty((self.capacity, *shape), dtype=dt)
                       for k, (shape, dt) in self.layout.items()}
        self.size, self.stride = 0, 1
        self._shared = False  # trajectory() handed out views of the buffers

    def add(self, block: Trajectory, step0: int) -> None:
        """Adds the block whose first row is control step ``step0`` (0-based)."""
        k = len(block.t_s)
        while True:
            first = -step0 % self.stride  # the block's first row at a multiple of the stride
            rows = slice(first, k, self.stride)  # a view: one copy, into the buffer
            kept = len(range(first, k, self.stride))
            if kept <= self.capacity - self.size:
                break
            self._halve()
        for name, arr in self.arrays.items():
            arr[self.size:self.size + kept] = getattr(block, name)[rows]
        self.size += kept

    def _halve(self) -> None:
        self._unshare()
        keep = np.arange(0, self.size, 2)
        for arr in self.arrays.values():
            arr[:len(keep)] = arr[keep]
        self.size, self.stride = len(keep), self.stride * 2

    def _unshare(self) -> None:
        """Before moving kept rows (:meth:`_halve`) after a :meth:`trajectory` handed them
        out: new buffers with the kept rows (new rows go past the handed-out ones)."""
        if self._shared:
            for k, a in self.arrays.items():
                fresh = np.empty_like(a)
                fresh[:self.size] = a[:self.size]
                self.arrays[k] = fresh
            self._shared = False

    def trajectory(self) -> Trajectory:
        """The kept samples: views of the buffers, which no later write changes (the next
        write into kept rows goes to new buffers)."""
        self._shared = True
        return Trajectory(**{k: a[:self.size] for k, a in self.arrays.items()})


class StreamLog:
    """Sample log of a streamed run (see the module docstring).

    Args:
        n_drones: Team size N.
        accumulator: Measures every sample.
        recorder: Writes the ``.rrd`` (or None).
        trajectory_budget_bytes: Memory of the decimated trajectory.
        block_steps: Samples per block (default from :data:`BLOCK_BUDGET_BYTES`).
    """

    def __init__(self, n_drones: int, *, accumulator: MetricsAccumulator,
                 recorder: Recorder | None = None,
                 trajectory_budget_bytes: int = TRAJECTORY_BUDGET_BYTES,
                 block_steps: int | None = None) -> None:
        self.n = n_drones
        per = sample_bytes(n_drones)
        self.block_steps = int(block_steps or min(256, max(16, BLOCK_BUDGET_BYTES // per)))
        self.layout = field_layout(n_drones)
        self.block = {k: np.zeros((self.block_steps, *shape), dtype=dt)
                      for k, (shape, dt) in self.layout.items()}
        self.accumulator, self.recorder = accumulator, recorder
        self.decimated = Decimated(n_drones, max(64, trajectory_budget_bytes // per))
        self.rows = 0  # filled rows of the block
        self.steps = 0  # samples flushed so far
        self.sensed: list[tuple[float, np.ndarray]] = []
        self.sensed_points = 0
        self.closed = False
        self.t_last = 0.0  # time of the last sample, s

    def __len__(self) -> int:
        return self.steps + self.rows

    @property
    def sample_stride(self) -> int:
        """The decimated trajectory holds every this-many-th control step."""
        return self.decimated.stride

    def append(self, t_s: float, state: TeamState, ref: Reference, u: np.ndarray,
               rotors: RotorBank, thrust_n: np.ndarray, active: np.ndarray,
               z_meas_m: np.ndarray, extras: dict | None = None) -> None:
        """Adds one sample (copied into the block); a full block is flushed."""
        j = self.rows
        write_sample(self.block, j, t_s, state, ref, u, rotors, thrust_n, active, z_meas_m,
                     extras)
        self.rows = j + 1
        self.t_last = float(t_s)
        if self.rows == self.block_steps:
            self.flush()

    def sense(self, hits: list[tuple[float, np.ndarray]]) -> None:
        """Obstacle-sensor hits (t_s, (k, 3) points): recorded, and kept in the Result up to
        :data:`SENSED_POINTS_KEPT` points."""
        if self.recorder is not None:
            self.recorder.sensed(hits)
        for t, pts in hits:
            if self.sensed_points + len(pts) <= SENSED_POINTS_KEPT:
                self.sensed.append((t, pts))
                self.sensed_points += len(pts)

    def flush(self) -> None:
        """Measures, records and thins the filled rows of the block."""
        if self.rows == 0:
            return
        block = Trajectory(**{k: a[:self.rows] for k, a in self.block.items()})
        derived = self.accumulator.update(block)
        if self.recorder is not None:
            self.recorder.write(block, self.steps, derived.separation_m,
                                derived.formation_error_m)
        self.decimated.add(block, self.steps)
        self.steps += self.rows
        self.rows = 0

    def freeze(self) -> Trajectory:
        """Flushes the block; the decimated trajectory (every sample while it fits)."""
        self.flush()
        return self.decimated.trajectory()

    def metrics(self, result: Result) -> dict:
        """The metrics document, measured at full rate (``result`` supplies status etc.)."""
        self.flush()
        return self.accumulator.finish(result)

    def finish(self, result: Result) -> Result:
        """``result`` with the metrics measured at full rate; the recording is finished."""
        try:
            result = dataclasses.replace(result, metrics=self.metrics(result))
        finally:
            self.close(result)
        return result

    def close(self, result: Result | None = None) -> None:
        """Finishes the recording (summary, events, footer); without a Result (an error
        part-way), just closes the file so that what was written stays readable."""
        if self.closed:
            return
        self.closed = True
        if self.recorder is not None:
            if result is None:
                self.recorder.abort()
            else:
                self.recorder.finish(result)


def log_factory(cfg: StreamConfig, *, scenario: Scenario, controller: str, seed: int,
                route: Route, initial_p_W: np.ndarray, hull_radius_m: float,
                control_dt_s: float, gust_windows: Iterable[tuple[float, float, float]] = ()
                ) -> Callable[[int], StreamLog]:
    """A :class:`~mjquad.task.TeamTask` log factory for a streamed run of ``scenario``.

    The returned callable (called by the task at each reset with N) makes the accumulator
    and opens the recording (when ``cfg.rrd_path`` is set).

    Args:
        cfg: How to stream.
        scenario: The scenario flown.
        controller: Controller name.
        seed: The run's seed.
        route: The nominal mission path.
        initial_p_W: Positions at reset, (N, 3) m.
        hull_radius_m: Horizontal radius of a drone's hull, m.
        control_dt_s: Control period, s.
        gust_windows: (start_s, end_s, sign) of every gust the run may see.
    """
    sc = scenario
    planned = int(round(sc.duration_s / control_dt_s))
    gusts = tuple(tuple(map(float, w)) for w in gust_windows)
    p0 = np.array(initial_p_W, dtype=float)

    def make(n: int) -> StreamLog:
        acc = MetricsAccumulator(route=route, n_drones=n, initial_p_W=p0,
                                 obstacles=sc.obstacles, hull_radius_m=hull_radius_m,
                                 gust_windows=gusts)
        rec = None
        if cfg.rrd_path is not None:
            rec = Recorder(cfg.rrd_path, n_drones=n, control_dt_s=control_dt_s,
                           planned_steps=planned,
                           recording_id=recording_id_of(sc.name, controller, seed),
                           name=f"{sc.name} {controller} seed {seed}",
                           obstacles=sc.obstacles, zone_radius_m=sc.safety.zone_radius_m,
                           rate_hz=cfg.rate_hz, wind=sc.wind.kind != "none",
                           application_id=cfg.application_id)
        return StreamLog(n, accumulator=acc, recorder=rec,
                         trajectory_budget_bytes=cfg.trajectory_budget_bytes)

    return make
