"""What a simulation returns: arrays sampled at the control rate, events and metrics.

A :class:`Result` is plain data: the metrics, the recording and the figures are functions of it
alone, it pickles (a worker process can return it), and :func:`save` / :func:`load` write it to
one ``.npz`` file (numpy arrays plus a JSON document) and read it back, so a saved run can be
measured and recorded again later. Nothing in the simulation loop writes files or prints.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjquad.physics.rotations import euler_zyx
from mjquad.state import Event, Obstacle

#: Run outcomes, as written to the metrics JSON (``interrupted``: stopped by SIGINT/SIGTERM).
STATUSES = ("completed", "collision", "crashed", "diverged", "blocked", "interrupted")


@dataclass(frozen=True)
class Trajectory:
    """Team state sampled after every control step; T samples, N drones.

    Attributes:
        t_s: Sample times, shape (T,), s.
        p_W: Positions of the body origins (= CoM) in the world frame, shape (T, N, 3), m.
        q_WB: Body-to-world quaternions (w, x, y, z), shape (T, N, 4).
        v_W: Linear velocities in the world frame, shape (T, N, 3), m/s.
        w_B: Angular velocities in the body frame, shape (T, N, 3), rad/s.
        p_ref_W: Position references, shape (T, N, 3), m.
        yaw_ref_rad: Yaw references, shape (T, N), rad.
        u: Commanded U1 [N], U2, U3, U4 [N m] per drone, shape (T, N, 4).
        rotor_cmd_rpm: Rotor speed commands after saturation, shape (T, N, 4), RPM.
        rotor_speed_rpm: Actual rotor speeds (after the motor lag), shape (T, N, 4), RPM.
        thrust_n: Rotor thrusts applied, shape (T, N, 4), N.
        active: Whether each drone's motors are running, shape (T, N).
        z_meas_m: Altitude the controllers saw (noisy when a sensor says so), shape (T, N), m.
        slot_W: Ideal formation slot of each drone given the true leader state, (T, N, 3), m
            (the drone's own reference where it has no slot, e.g. a single drone).
        leader: Index of the team's leader at each sample, (T,).
        wind_W: Wind velocity at each drone, (T, N, 3), m/s.
        drag_W: Body drag force on each drone, world frame, (T, N, 3), N.
        p_meas_W: Last reading of the position sensors, (T, N, 3), m: GNSS x, y (NaN before
            the first fix arrives) and the altimeter's z. The truth when sensors are perfect.
        p_est_W: Position the state estimator returned, (T, N, 3), m.
        v_est_W: Velocity the state estimator returned, world frame, (T, N, 3), m/s.
        rpy_est_rad: Roll, pitch, yaw (Z-Y-X) the estimator returned, (T, N, 3), rad.
        The four estimator series default to the truth (p_W, v_W, the Euler angles of q_WB)
        when not given (perfect sensors; files saved before they existed). A full log
        (:class:`~mjquad.io.log.TrajectoryLog`) of perfect sensors shares the truth's arrays
        for p_meas_W, p_est_W and v_est_W (stored once): p_W and v_W, and those three,
        are then read-only (``np.array(tr.p_W)`` gives a copy to edit in place).
    """

    t_s: np.ndarray
    p_W: np.ndarray
    q_WB: np.ndarray
    v_W: np.ndarray
    w_B: np.ndarray
    p_ref_W: np.ndarray
    yaw_ref_rad: np.ndarray
    u: np.ndarray
    rotor_cmd_rpm: np.ndarray
    rotor_speed_rpm: np.ndarray
    thrust_n: np.ndarray
    active: np.ndarray
    z_meas_m: np.ndarray
    slot_W: np.ndarray
    leader: np.ndarray
    wind_W: np.ndarray
    drag_W: np.ndarray
    p_meas_W: np.ndarray | None = None
    p_est_W: np.ndarray | None = None
    v_est_W: np.ndarray | None = None
    rpy_est_rad: np.ndarray | None = None

    def __post_init__(self) -> None:
        truth = {"p_meas_W": self.p_W, "p_est_W": self.p_W, "v_est_W": self.v_W}
        for name, value in truth.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.array(value, dtype=float))
        if self.rpy_est_rad is None:
            q = np.asarray(self.q_WB, dtype=float)
            rpy = euler_zyx(q.reshape(-1, 4)).reshape(*q.shape[:-1], 3)
            object.__setattr__(self, "rpy_est_rad", rpy)

    @property
    def n_drones(self) -> int:
        """Team size N."""
        return int(self.p_W.shape[1])


@dataclass(frozen=True)
class Route:
    """The nominal mission path (what :class:`mjquad.team.mission.Mission` is built from).

    Attributes:
        start_m: Start of the path (x, y), m.
        altitude_m: Mission altitude, m.
        waypoints_m: Waypoints (x, y) after the start, m.
        speed_mps: Speed along the path, m/s.
        depart_s: Time the team leaves the start, s.
        yaw_rad: Heading reference, rad.
    """

    start_m: tuple[float, float]
    altitude_m: float
    waypoints_m: tuple[tuple[float, float], ...] = ()
    speed_mps: float = 1.0
    depart_s: float = 0.0
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class Result:
    """Everything one run produced, and everything its metrics and recording need.

    Attributes:
        scenario: Scenario name.
        controller: Controller type (``"pid"`` or ``"backstepping"``).
        seed: Seed of the run's random generator.
        status: One of :data:`STATUSES`.
        message: Why the run ended (empty when it completed).
        trajectory: Sampled team state.
        events: Chronological events.
        obstacles: Obstacles of the arena.
        roles: Role of each drone at the start (``"leader"`` or ``"follower"``).
        physics_steps: MuJoCo steps taken.
        physics_timestep_s: MuJoCo timestep, s.
        control_timestep_s: Controller period, s.
        wall_time_s: Wall-clock time of the stepping loop, s.
        route: The nominal mission path.
        initial_p_W: Positions at the start of the run, (N, 3) m.
        hull_radius_m: Horizontal radius of a drone's collision hull about its CoM, m.
        zone_radius_m: Radius of the avoidance safety zone, m.
        gust_windows: (start_s, end_s, sign) of each discrete gust that started before the
            last sample (empty without gusts).
        detours: Planned half-circle rescue manoeuvres (final plans), JSON-like dicts.
        sensed: Obstacle-sensor hits: (t_s, (k, 3) points in m) per scan that hit something.
        counters: Named counts, e.g. rotor command saturations.
        metrics: Filled by :func:`mjquad.io.metrics.attach` (or, for a streamed run, by
            accumulators fed every control step).
        sample_stride: The trajectory holds every ``sample_stride``-th control step (1: all
            of them). A long streamed run keeps a decimated trajectory in bounded memory; its
            metrics were accumulated at the full control rate.
    """

    scenario: str
    controller: str
    seed: int
    status: str
    message: str
    trajectory: Trajectory
    events: tuple[Event, ...]
    obstacles: tuple[Obstacle, ...]
    roles: tuple[str, ...]
    physics_steps: int
    physics_timestep_s: float
    control_timestep_s: float
    wall_time_s: float
    route: Route
    initial_p_W: np.ndarray
    hull_radius_m: float = 0.0
    zone_radius_m: float = 0.0
    gust_windows: tuple[tuple[float, float, float], ...] = ()
    detours: tuple[dict, ...] = ()
    sensed: tuple[tuple[float, np.ndarray], ...] = ()
    counters: dict[str, int] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    sample_stride: int = 1

    @property
    def sim_time_s(self) -> float:
        """Simulated time covered, s."""
        return float(self.physics_steps * self.physics_timestep_s)


#: Format tag of the saved file (bumped when the layout changes).
FORMAT = "mjquad-result/1"


def save(result: Result, path: str | Path) -> Path:
    """Writes ``result`` to one ``.npz`` file (arrays + a JSON document); returns the path.

    Args:
        result: The run.
        path: Output file; ``.npz`` is appended by numpy when missing.
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"trajectory.{f.name}": getattr(result.trajectory, f.name)
              for f in dataclasses.fields(Trajectory)}
    arrays["initial_p_W"] = np.asarray(result.initial_p_W, dtype=float)
    pts = [np.asarray(p, dtype=float).reshape(-1, 3) for _, p in result.sensed]
    arrays["sensed.t_s"] = np.array([t for t, _ in result.sensed], dtype=float)
    arrays["sensed.counts"] = np.array([len(p) for p in pts], dtype=np.int64)
    arrays["sensed.points"] = np.concatenate(pts) if pts else np.zeros((0, 3))
    doc = {
        "format": FORMAT,
        **{f.name: getattr(result, f.name) for f in dataclasses.fields(Result)
           if f.name not in ("trajectory", "initial_p_W", "sensed")},
    }
    doc["events"] = [dataclasses.asdict(e) for e in result.events]
    doc["obstacles"] = [dataclasses.asdict(o) for o in result.obstacles]
    doc["route"] = dataclasses.asdict(result.route)
    arrays["document"] = np.array(json.dumps(doc, default=_json_default))
    with path.open("wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path


def load(path: str | Path) -> Result:
    """Reads a file written by :func:`save`.

    Raises:
        ValueError: if the file is not a saved mjquad result (the message names it).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        why = ("not a .npz archive" if "pickle" in str(e) or "zip" in str(e).lower()
               else str(e))
        raise ValueError(f"{path}: not a saved mjquad result ({why})") from None
    if "document" not in arrays:
        raise ValueError(f"{path}: not a saved mjquad result (no document)")
    doc = json.loads(str(arrays["document"]))
    if doc.get("format") != FORMAT:
        raise ValueError(f"{path}: format {doc.get('format')!r}, expected {FORMAT!r}")
    del doc["format"]
    traj = Trajectory(**{f.name: arrays.get(f"trajectory.{f.name}")
                         for f in dataclasses.fields(Trajectory)})
    counts = arrays["sensed.counts"]
    chunks = np.split(arrays["sensed.points"], np.cumsum(counts)[:-1]) if len(counts) else []
    sensed = tuple((float(t), p) for t, p in zip(arrays["sensed.t_s"], chunks, strict=True))
    doc["events"] = tuple(Event(**e) for e in doc["events"])
    doc["obstacles"] = tuple(Obstacle(o["shape"], tuple(o["center_m"]), tuple(o["size_m"]))
                             for o in doc["obstacles"])
    r = doc["route"]
    doc["route"] = Route(tuple(r["start_m"]), r["altitude_m"],
                         tuple(tuple(w) for w in r["waypoints_m"]), r["speed_mps"],
                         r["depart_s"], r["yaw_rad"])
    doc["roles"] = tuple(doc["roles"])
    doc["gust_windows"] = tuple(tuple(w) for w in doc["gust_windows"])
    doc["detours"] = tuple(doc["detours"])
    return Result(trajectory=traj, initial_p_W=arrays["initial_p_W"], sensed=sensed, **doc)


def _json_default(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"cannot save {type(x).__name__} in a result document")
