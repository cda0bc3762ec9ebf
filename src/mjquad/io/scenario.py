"""Scenario TOML -> frozen, validated dataclasses. Errors name the file, key and value.

Each key is declared once, as a field of a section dataclass below (default, unit, check and
doc in its metadata, see :mod:`mjquad.io.schema`); :func:`from_dict` loads them with the
generic loader and then applies the rules that involve several keys (:func:`_rules`). Keys are
added over releases, never renamed. Unknown keys, wrong types and impossible values raise
:class:`ScenarioError` with one line: ``<file>: <key> = <value>: <reason>``.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mjquad.io import tomlfile
from mjquad.io.schema import (
    SchemaError,
    all_of,
    boolean,
    count,
    document,
    index,
    internal,
    key,
    list_of,
    non_negative,
    number,
    one_of,
    positive,
    section,
    tables,
    text,
    vector,
)
from mjquad.io.schema import load as load_schema
from mjquad.resources import scenario_dir
from mjquad.state import Obstacle

#: Longest simulated time a scenario may ask for, s (one day).
MAX_DURATION_S = 86400.0


class ScenarioError(ValueError):
    """A scenario file is unreadable or invalid; ``str(err)`` is the one-line message."""


def _registry(module: str, name: str) -> Callable[[], Iterable[str]]:
    """The names of a registry, imported when first checked (the controller and arena modules
    import dm_control, which loading a scenario does not need)."""
    return lambda: getattr(importlib.import_module(module), name)


_CONTROLLERS = _registry("mjquad.control.registry", "CONTROLLERS")
_SHAPES = _registry("mjquad.team.formation", "SHAPES")
_INTEGRATORS = _registry("mjquad.physics.arena", "INTEGRATORS")
_WIND_KINDS = _registry("mjquad.physics.wind", "WIND_KINDS")


def _nonzero(v: list) -> str | None:
    return "must not be the zero vector" if math.hypot(*v) == 0 else None


# ---------------------------------------------------------------------------------- sections

@document
@dataclass(frozen=True)
class Physics:
    """``[physics]``: MuJoCo stepping and which aerodynamic effects are modelled."""

    timestep_s: float = key(0.005, check=positive, unit="s",
                            doc="Physics timestep (at most 0.01 s for the rotor dynamics)")
    control_timestep_s: float = key(0.01, check=positive, unit="s",
                                    doc="Control period, an integer multiple of timestep_s")
    guidance_timestep_s: float = key(
        0.0, check=non_negative, unit="s",
        doc="Period of the guidance layer (radio, leader-follower, formation, avoidance); "
            "an integer multiple of control_timestep_s, or 0 for every control step")
    integrator: str = key("Euler", check=one_of(_INTEGRATORS), doc="MuJoCo integrator")
    air_density_kgpm3: float = key(1.293, check=non_negative, unit="kg/m^3",
                                   doc="Air density seen by rotors and body drag")
    ground_effect: bool = key(True, check=boolean, doc="Model the rotors' ground effect")
    body_drag: bool = key(True, check=boolean, doc="Model the body's translational drag")
    rotor_inertia: bool = key(True, check=boolean,
                              doc="Model the rotors' gyroscopic and reaction torques")
    record_rate_hz: float = key(25.0, check=positive, unit="Hz",
                                doc="Rate of poses and time series in the .rrd recording, at "
                                "most the control rate (events are exact)")


@document
@dataclass(frozen=True)
class ControllerCfg:
    """``[controller]``: which flight controller and gain preset."""

    type: str = key("pid", check=one_of(_CONTROLLERS), doc="Controller name")
    gains: str = key("default", check=text, doc="Gain preset name or path to a gain file")


@document
@dataclass(frozen=True)
class Team:
    """``[team]``: the drones and their formation."""

    size: int = key(1, check=count, doc="Number of drones (at most 1000)")
    leader: int = key(0, check=index, doc="Index of the leader, < size")
    formation: str = key("line", check=one_of(_SHAPES), doc="Initial formation shape")
    spacing_m: float = key(10.0, check=positive, unit="m", doc="Distance between slots")
    offsets_m: tuple[tuple[float, float, float], ...] = key(
        (), check=list_of(vector((2, 3))), unit="m", pad=True,
        doc="Slot offsets (x, y[, z]) in the leader's frame, one per drone, for 'custom'")


@document
@dataclass(frozen=True)
class MissionCfg:
    """``[mission]``: the leader's take-off and path."""

    altitude_m: float = key(5.0, check=positive, unit="m", doc="Flight altitude")
    speed_mps: float = key(2.0, check=positive, unit="m/s", doc="Leader's cruise speed")
    start_m: tuple[float, float] = key((0.0, 0.0), check=vector(2), unit="m",
                                       doc="Leader's take-off point (x, y)")
    waypoints_m: tuple[tuple[float, float], ...] = key(
        (), check=list_of(vector(2)), unit="m", doc="Waypoints (x, y) flown in order")
    depart_s: float = key(5.0, check=non_negative, unit="s",
                          doc="Time the leader leaves the take-off point")
    yaw_deg: float = key(0.0, check=number, unit="deg", doc="Heading held by the team")


@document
@dataclass(frozen=True)
class Safety:
    """``[safety]``: obstacle avoidance and speed and separation limits."""

    zone_radius_m: float = key(20.0, check=positive, unit="m",
                               doc="Radius within which obstacles are avoided")
    shield_m: float = key(10.0, check=positive, unit="m",
                          doc="Distance at which the avoidance field starts acting")
    clearance_m: float = key(5.0, check=positive, unit="m",
                             doc="Clearance kept from obstacle surfaces")
    max_speed_mps: float = key(5.0, check=positive, unit="m/s", doc="Speed limit of a drone")
    min_separation_m: float = key(2.0, check=positive, unit="m",
                                  doc="Distance between drones counted as a collision")
    max_detour_m: float = key(150.0, check=positive, unit="m",
                              doc="Longest detour around an obstacle before giving up")


@document
@dataclass(frozen=True)
class Sensors:
    """``[sensors]``: measurement noise and bias."""

    altitude_noise_std_m: float = key(0.0, check=non_negative, unit="m",
                                      doc="Standard deviation of the altimeter's white noise")
    gyro_noise_std_radps: float = key(0.0, check=non_negative, unit="rad/s",
                                      doc="Standard deviation of the gyro's white noise")
    gyro_bias_radps: tuple[float, float, float] = key(
        (0.0, 0.0, 0.0), check=vector(3), unit="rad/s", doc="Constant gyro bias (x, y, z)")


@document
@dataclass(frozen=True)
class Wind:
    """``[wind]``: the wind field the drones fly in."""

    kind: str = key("none", check=one_of(_WIND_KINDS), doc="Wind model")
    speed_mps: float = key(0.0, check=non_negative, unit="m/s",
                           doc="Wind (or gust, or turbulence mean) speed, > 0 unless kind is none")
    direction: tuple[float, float, float] = key(
        (1.0, 0.0, 0.0), check=all_of(vector((2, 3)), _nonzero), pad=True,
        doc="Direction the wind blows towards (x, y[, z]), not normalised")
    period_s: float = key(10.0, check=positive, unit="s", doc="Time between gust onsets")
    duration_s: float = key(2.0, check=positive, unit="s",
                            doc="Length of one gust, at most period_s")


@document
@dataclass(frozen=True)
class Comms:
    """``[comms]``: the radio between drones."""

    latency_s: float = key(0.0, check=non_negative, unit="s", doc="Message delay")
    loss: float = key(0.0, check=non_negative, doc="Probability a message is lost, < 1")
    timeout_s: float = key(0.5, check=positive, unit="s",
                           doc="Age after which a neighbour's state is stale, > latency_s")


@document
@dataclass(frozen=True)
class Failure:
    """``[[failures]]``: a drone whose motors stop."""

    drone: int = key(check=index, doc="Index of the drone that fails, < team.size")
    at_s: float = key(check=non_negative, unit="s", doc="Time of the failure")


@document
@dataclass(frozen=True)
class Reconfigure:
    """``[[reconfigure]]``: a change of formation shape."""

    at_s: float = key(check=non_negative, unit="s", doc="Time of the change")
    formation: str = key(check=one_of(_SHAPES), doc="New shape (a named one, not 'custom')")


@document
@dataclass(frozen=True)
class ObstacleKeys:
    """``[[obstacles]]``: the keys of a :class:`mjquad.state.Obstacle` (which carries none)."""

    shape: str = key(check=one_of(("box", "cylinder")), doc="Solid's shape")
    center_m: tuple[float, float, float] = key(
        check=vector(3), unit="m", doc="Centre of the solid (x, y, z), z - height/2 >= 0")
    size_m: tuple[float, ...] = key(check=vector((2, 3), positive), unit="m",
                                    doc="Box: extents (x, y, z); cylinder: (radius, height)")


@document
@dataclass(frozen=True)
class Scenario:
    """One experiment, as written in its TOML file (defaults filled in)."""

    name: str = key(check=text, doc="Name of the run (default: the file's stem)")
    description: str = key("", check=text, doc="One sentence on what the scenario shows")
    duration_s: float = key(20.0, check=positive, unit="s",
                            doc="Simulated time, at most one day (86400 s)")
    seed: int = key(0, check=index, doc="Seed of every random draw (noise, radio, wind)")
    physics: Physics = section(Physics, doc="Stepping and modelled effects")
    controller: ControllerCfg = section(ControllerCfg, doc="Controller and gains")
    team: Team = section(Team, doc="Drones and formation")
    mission: MissionCfg = section(MissionCfg, doc="Take-off and path")
    obstacles: tuple[Obstacle, ...] = tables(ObstacleKeys, into=Obstacle,
                                             doc="Static obstacles on the floor")
    safety: Safety = section(Safety, doc="Avoidance and limits")
    sensors: Sensors = section(Sensors, doc="Sensor noise")
    wind: Wind = section(Wind, doc="Wind field")
    comms: Comms = section(Comms, doc="Radio")
    failures: tuple[Failure, ...] = tables(Failure, doc="Motor failures")
    reconfigure: tuple[Reconfigure, ...] = tables(Reconfigure, doc="Formation changes")
    source: str = internal("<memory>", doc="File the scenario was read from")


# ---------------------------------------------------------------------------------- loading

def resolve(name_or_path: str | Path) -> Path:
    """A built-in scenario name (``obstacle``) or a path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    candidate = scenario_dir() / f"{name_or_path}.toml"
    if candidate.exists():
        return candidate
    known = ", ".join(sorted(x.stem for x in scenario_dir().glob("*.toml")))
    raise ScenarioError(f"unknown scenario {str(name_or_path)!r} (built-in: {known})")


def load(name_or_path: str | Path) -> Scenario:
    """Reads and validates a scenario; raises :class:`ScenarioError` with a one-line message."""
    path = resolve(name_or_path)
    raw = tomlfile.read(path, ScenarioError)
    return from_dict(raw, source=str(path), default_name=path.stem)


def from_dict(raw: dict[str, Any], *, source: str = "<memory>",
              default_name: str = "scenario") -> Scenario:
    """Validates a parsed TOML document; see :func:`load`.

    Args:
        raw: The document, as :mod:`tomllib` parses it.
        source: File name that prefixes error messages (and is stored in the scenario).
        default_name: The scenario's name when the document gives none.
    """
    try:
        sc = load_schema(Scenario, raw, defaults={"name": default_name, "source": source})
        _rules(sc, raw)
    except SchemaError as e:
        raise ScenarioError(f"{source}: {e}") from None
    return sc


def _rules(sc: Scenario, raw: dict[str, Any]) -> None:
    """The rules that involve several keys (the loader has checked each key on its own).

    Args:
        sc: The loaded scenario.
        raw: Its document (for values shown as written).

    Raises:
        SchemaError: naming the first key that breaks a rule.
    """
    for k, ob in enumerate(sc.obstacles):
        want = 3 if ob.shape == "box" else 2
        if len(ob.size_m) != want:
            raise SchemaError(f"obstacles[{k}].size_m", raw["obstacles"][k]["size_m"],
                              f"a {ob.shape} needs {want} sizes "
                              f"({'x, y, z extents' if want == 3 else 'radius, height'})")
    if sc.duration_s > MAX_DURATION_S:
        raise SchemaError("duration_s", raw.get("duration_s", sc.duration_s),
                          f"must be <= {MAX_DURATION_S:.0f} s (one day of simulated time)")
    ph = sc.physics
    if ph.record_rate_hz > 1.0 / ph.control_timestep_s * (1 + 1e-9):
        raise SchemaError("physics.record_rate_hz", ph.record_rate_hz, "must be <= the control "
                          f"rate 1 / physics.control_timestep_s = {1 / ph.control_timestep_s:g} Hz")
    if ph.timestep_s > 0.01:
        raise SchemaError("physics.timestep_s", ph.timestep_s,
                          "must be <= 0.01 s for the rotor dynamics")
    ratio = ph.control_timestep_s / ph.timestep_s
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise SchemaError("physics.control_timestep_s", ph.control_timestep_s,
                          f"must be an integer multiple of physics.timestep_s = {ph.timestep_s}")
    if ph.guidance_timestep_s:
        ratio = ph.guidance_timestep_s / ph.control_timestep_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise SchemaError("physics.guidance_timestep_s", ph.guidance_timestep_s,
                              "must be 0 or an integer multiple of physics.control_timestep_s = "
                              f"{ph.control_timestep_s}")
    if ph.control_timestep_s > sc.duration_s:
        raise SchemaError("physics.control_timestep_s", ph.control_timestep_s,
                          f"must not exceed duration_s = {sc.duration_s}")
    t = sc.team
    if t.leader >= t.size:
        raise SchemaError("team.leader", t.leader, f"must be < team.size = {t.size}")
    if t.offsets_m and len(t.offsets_m) != t.size:
        raise SchemaError("team.offsets_m", [list(o) for o in t.offsets_m],
                          f"needs one offset per drone (team.size = {t.size})")
    if t.formation == "custom" and not t.offsets_m:
        raise SchemaError("team.formation", t.formation, "'custom' needs team.offsets_m")
    if t.size > 1000:
        raise SchemaError("team.size", t.size, "must be <= 1000")
    for k, r in enumerate(sc.reconfigure):
        if r.formation == "custom":
            raise SchemaError(f"reconfigure[{k}].formation", r.formation,
                              "reconfiguring to 'custom' is not supported (give a named shape)")
        if r.at_s > sc.duration_s:
            raise SchemaError(f"reconfigure[{k}].at_s", r.at_s,
                              f"is after duration_s = {sc.duration_s}")
    for k, f in enumerate(sc.failures):
        if f.drone >= t.size:
            raise SchemaError(f"failures[{k}].drone", f.drone, f"must be < team.size = {t.size}")
        if f.at_s > sc.duration_s:
            raise SchemaError(f"failures[{k}].at_s", f.at_s,
                              f"is after duration_s = {sc.duration_s}")
    for k, ob in enumerate(sc.obstacles):
        if ob.center_m[2] - (ob.size_m[2] if ob.shape == "box" else ob.size_m[1]) / 2 < -1e-9:
            raise SchemaError(f"obstacles[{k}].center_m", list(ob.center_m),
                              "puts the obstacle below the floor (z - height/2 < 0)")
    if sc.comms.loss >= 1:
        raise SchemaError("comms.loss", sc.comms.loss, "must be < 1 (a probability)")
    if sc.comms.timeout_s <= sc.comms.latency_s:
        raise SchemaError("comms.timeout_s", sc.comms.timeout_s,
                          f"must exceed comms.latency_s = {sc.comms.latency_s}")
    from mjquad.team import formation as fm

    if t.formation != "custom" and not fm.admits(t.formation, t.size):
        try:
            fm.slots(t.formation, t.size, 1.0)
        except fm.FormationError as e:
            raise SchemaError("team.formation", t.formation, str(e)) from None
    if t.size > 1:
        _spacing_rule(sc)
    if sc.mission.speed_mps >= sc.safety.max_speed_mps:
        raise SchemaError("mission.speed_mps", sc.mission.speed_mps,
                          f"must be below safety.max_speed_mps = {sc.safety.max_speed_mps} "
                          "(the followers need headroom to keep their slots)")
    if sc.wind.kind == "gusts" and sc.wind.duration_s > sc.wind.period_s:
        raise SchemaError("wind.duration_s", sc.wind.duration_s,
                          f"must not exceed wind.period_s = {sc.wind.period_s}")
    if sc.wind.kind != "none" and sc.wind.speed_mps == 0:
        raise SchemaError("wind.speed_mps", sc.wind.speed_mps,
                          f"must be > 0 for wind.kind = {sc.wind.kind!r}")


def _spacing_rule(sc: Scenario) -> None:
    """Slots no closer than the smallest spacing the formation logic flies safely.

    That spacing is the closest two drones may come (``safety.min_separation_m``, or two
    hull radii if larger) plus the relative tracking allowance of
    :func:`mjquad.team.formation.min_spacing_m`; transitions keep the references that far
    apart, so the drones stay outside ``min_separation_m``.

    Raises:
        SchemaError: naming ``team.spacing_m`` or ``team.offsets_m`` and the smallest spacing.
    """
    from mjquad.team import formation as fm

    t, limit, speed = sc.team, sc.safety.min_separation_m, sc.mission.speed_mps
    age = sc.comms.latency_s + (sc.physics.guidance_timestep_s or sc.physics.control_timestep_s)
    hull = hull_radius_m()
    least = fm.min_spacing_m(max(limit, 2.0 * hull), age, speed)
    why = (f"the smallest spacing flown safely is {least:.2f} m (safety.min_separation_m = "
           f"{limit:g} m, or two hull radii = {2.0 * hull:.2f} m if larger, plus a "
           f"{fm.TRACKING_ALLOWANCE_M:g} m tracking allowance and {2 * age * speed:.2f} m for "
           f"the {age:g} s age of the leader's messages at mission.speed_mps = {speed:g})")
    if t.spacing_m < least - 1e-9:
        raise SchemaError("team.spacing_m", t.spacing_m, f"is too tight: {why}")
    if t.formation == "custom" and len(t.offsets_m) == t.size:
        import numpy as np

        closest = fm.min_distance(np.array(t.offsets_m, dtype=float))
        if closest < least - 1e-9:
            raise SchemaError("team.offsets_m", [list(o) for o in t.offsets_m],
                              f"puts two slots {closest:.2f} m apart: {why}")


def hull_radius_m() -> float:
    """Horizontal reach of the shipped vehicle's collision geoms about its CoM, m: each geom's
    bounding sphere (right for any attitude), read from the MJCF once."""
    global _HULL_RADIUS_M
    if _HULL_RADIUS_M is None:
        import mujoco

        from mjquad.resources import os4_model_path

        model = mujoco.MjModel.from_xml_path(str(os4_model_path()))
        _HULL_RADIUS_M = max((math.hypot(*model.geom_pos[g, :2]) + float(model.geom_rbound[g])
                              for g in range(model.ngeom)
                              if model.geom_contype[g] or model.geom_conaffinity[g]),
                             default=0.0)
    return _HULL_RADIUS_M


_HULL_RADIUS_M: float | None = None
