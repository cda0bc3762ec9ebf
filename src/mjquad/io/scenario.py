"""Scenario TOML -> frozen, validated dataclasses. Errors name the file, key and value.

Each key is declared once, as a field of a section dataclass below (default, unit, check and
doc in its metadata, see :mod:`mjquad.io.schema`); :func:`from_dict` loads them with the
generic loader and then applies the rules that involve several keys
(:func:`mjquad.io.scenario_rules.rules`). Keys are added over releases, never renamed.
Unknown keys, wrong types and impossible values raise :class:`ScenarioError` with one line:
``<file>: <key> = <value>: <reason>``.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mjquad.io import tomlfile
from mjquad.io.scenario_rules import (  # noqa: F401  (re-exported)
    MAX_DURATION_S,
    file_rules,
    hull_radius_m,
    rules,
)
from mjquad.io.schema import (
    TOO_BIG,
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
    if math.hypot(*v) == 0:
        return "must not be the zero vector"
    if sum(x * x for x in v) == 0:  # the field normalises it by its squared length
        return "is too short to give a direction (scale it up)"
    return None


#: Largest seed: the environment seeds numpy's legacy ``RandomState`` (32 bits).
MAX_SEED = 2**32 - 1


def _seed(v: Any) -> str | None:
    return index(v) or (None if v <= MAX_SEED else f"must be <= {MAX_SEED} (2**32 - 1)")


def _duration(v: Any) -> str | None:
    """A number > 0; its upper bound is the rule's (``must be <= 86400 s``)."""
    err = positive(v)
    return None if err == TOO_BIG else err


def _file_name(v: Any) -> str | None:
    """A run name: it names the output files (``runs/<name>_<controller>_seed<N>.json``)."""
    if text(v):
        return text(v)
    if not v.strip() or v.strip(".") == "":
        return "must be a non-empty name"
    if len(v) > 100:
        return "must be at most 100 characters (it names the output files)"
    bad = sorted({c for c in v if c in "/\\" or not c.isprintable()})
    return f"must be usable as a file name (no {' '.join(map(repr, bad))})" if bad else None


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
    rotor_inflow_thrust: bool = key(
        False, check=boolean,
        doc="Rotor thrust with the inflow ratio (blade-element momentum on each hub's "
            "air-relative velocity: climb and downdrafts lower it, descent and updrafts raise "
            "it); still-air hover keeps the measured polynomial")
    rotor_inflow_torque: bool = key(
        False, check=boolean, doc="Rotor drag torque with the inflow and advance ratios")
    rotor_hub_force: bool = key(
        False, check=boolean,
        doc="Rotor hub forces H against each hub's in-plane air-relative velocity, applied at "
            "the hubs (with their moments)")
    rotor_rolling_moment: bool = key(
        False, check=boolean,
        doc="Rotor rolling moments Rm of the advancing and retreating blades in edgewise flow")
    record_rate_hz: float = key(25.0, check=positive, unit="Hz",
                                doc="Rate of poses and time series in the .rrd recording, at "
                                "most the control rate (events are exact)")

    def __post_init__(self) -> None:
        rotor = (self.rotor_inflow_thrust or self.rotor_inflow_torque or self.rotor_hub_force
                 or self.rotor_rolling_moment)
        if rotor and not self.air_density_kgpm3 > 0:
            raise SchemaError("physics.air_density_kgpm3", self.air_density_kgpm3,
                              "must be > 0 while a rotor_inflow_*, rotor_hub_force or "
                              "rotor_rolling_moment term is on")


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
    """``[sensors]``: noise, bias, rate and latency of each sensor (all zero: the controllers
    see the true state, else the state estimator's output)."""

    altitude_noise_std_m: float = key(0.0, check=non_negative, unit="m",
                                      doc="Standard deviation of the altimeter's white noise")
    gyro_noise_std_radps: float = key(0.0, check=non_negative, unit="rad/s",
                                      doc="Standard deviation of the gyro's white noise")
    gyro_bias_radps: tuple[float, float, float] = key(
        (0.0, 0.0, 0.0), check=vector(3), unit="rad/s", doc="Constant gyro bias (x, y, z)")
    gnss_noise_std_m: float = key(0.0, check=non_negative, unit="m",
                                  doc="Standard deviation of the GNSS's white noise on x and y")
    gnss_rate_hz: float = key(0.0, check=non_negative, unit="Hz",
                              doc="GNSS fixes per second; 0 for one every control step")
    gnss_latency_s: float = key(0.0, check=non_negative, unit="s",
                                doc="Age of a GNSS fix when it reaches the estimator")
    accel_noise_std_mps2: float = key(0.0, check=non_negative, unit="m/s^2", doc="Standard "
                                      "deviation of the accelerometer's noise per control step")
    accel_bias_mps2: tuple[float, float, float] = key(
        (0.0, 0.0, 0.0), check=vector(3), unit="m/s^2", doc="Constant accelerometer bias, body")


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
    intensity: str = key("speed", check=one_of(_registry("mjquad.physics.turbulence", "LEVELS")),
                         doc="Turbulence level, the 20 ft (6 m) wind setting the Dryden "
                             "intensities: 'speed' for speed_mps, or light / moderate / severe "
                             "(MIL-F-8785C: 15 / 30 / 45 kt)")
    sigma_mps: tuple[float, float, float] = key((0.0, 0.0, 0.0), unit="m/s", check=all_of(
        vector(3), lambda v: "must hold numbers >= 0" if min(v) < 0 else None),
        doc="Turbulence intensities (u along the wind, v across, w up) replacing the "
            "handbook's; 0 keeps the handbook's value for that component")
    height_m: float = key(0.0, unit="m", check=lambda v: non_negative(v) or (
        None if v == 0 or 3.048 <= v <= 304.8 else "must be 0 (mission.altitude_m) or "
        "3.048..304.8 (10..1000 ft, the Dryden low-altitude range)"),
        doc="Height of the turbulence scales, 0 for mission.altitude_m (clamped to 10..1000 ft)")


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

    name: str = key(check=_file_name, doc="Name of the run and of its output files "
                    "(default: the file's stem)")
    description: str = key("", check=text, doc="One sentence on what the scenario shows")
    duration_s: float = key(20.0, check=_duration, unit="s",
                            doc="Simulated time, at most one day (86400 s)")
    seed: int = key(0, check=_seed, doc="Seed of every random draw (noise, radio, wind), "
                    "0 .. 2**32 - 1")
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

def _holds(test: Callable[[], bool]) -> bool:
    """``test()``, False where the OS cannot even look (a name too long for it)."""
    try:
        return test()
    except OSError:
        return False


def resolve(name_or_path: str | Path) -> Path:
    """A path to a TOML file, or a built-in scenario name (``obstacle``)."""
    text = str(name_or_path).strip()
    p = Path(name_or_path)
    if text and (_holds(p.is_file) or (p.suffix == ".toml" and not _holds(p.is_dir))):
        return p  # (a .toml path that does not exist: reading it names the file)
    candidate = scenario_dir() / f"{name_or_path}.toml"
    if text and _holds(candidate.is_file):
        return candidate
    if text and _holds(p.is_dir):
        raise ScenarioError(f"{p}: is a folder, expected a scenario TOML file or a built-in "
                            "name")
    known = ", ".join(sorted(x.stem for x in scenario_dir().glob("*.toml")))
    raise ScenarioError(f"unknown scenario {str(name_or_path)!r} (built-in: {known})")


def load(name_or_path: str | Path, *, check_gains: bool = True) -> Scenario:
    """Reads and validates a scenario file (:func:`from_dict`, then the file-only rules and,
    unless ``check_gains`` is False (a command line that overrides them), the gain
    reference); raises :class:`ScenarioError` with a one-line message."""
    path = resolve(name_or_path)
    raw = read_document(path)
    sc = from_dict(raw, source=str(path), default_name=path.stem)
    try:
        file_rules(sc, raw)
    except SchemaError as e:
        raise ScenarioError(f"{path}: {e}") from None
    if check_gains:
        check_gains_reference(sc)
    return sc


def read_document(path: Path) -> dict[str, Any]:
    """The parsed TOML of a scenario file (not yet validated); an unreadable, invalid or
    empty file raises :class:`ScenarioError` with one line naming it."""
    raw = tomlfile.read(path, ScenarioError)
    if not raw:
        raise ScenarioError(f"{path}: empty scenario: the file has no keys (start from "
                            "a built-in one: `mjquad scenarios` lists them)")
    return raw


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
        sc = _derived_defaults(sc, raw)
        rules(sc, raw)
        sc = _gains_beside(sc)
    except SchemaError as e:
        raise ScenarioError(f"{source}: {e}") from None
    return sc


def _derived_defaults(sc: Scenario, raw: dict[str, Any]) -> Scenario:
    """Defaults that follow other keys: an unset ``physics.record_rate_hz`` is at most the
    control rate (a 20 Hz controller records at 20 Hz, not at the 25 Hz default)."""
    ph = sc.physics
    control_hz = 1.0 / ph.control_timestep_s
    if "record_rate_hz" not in raw.get("physics", {}) and ph.record_rate_hz > control_hz:
        sc = dataclasses.replace(sc, physics=dataclasses.replace(ph, record_rate_hz=control_hz))
    return sc


def _gains_beside(sc: Scenario) -> Scenario:
    """A relative ``controller.gains`` path missing from the working directory but present in
    the scenario file's folder, as that file's absolute path (a scenario and its gain file
    move together)."""
    p = Path(sc.controller.gains)
    if (p.suffix != ".toml" and len(p.parts) < 2) or p.is_absolute() or _holds(p.exists) \
            or sc.source == "<memory>":
        return sc  # a preset name, or a path found as given
    beside = Path(sc.source).parent / p
    if not _holds(beside.is_file):
        return sc
    return dataclasses.replace(
        sc, controller=dataclasses.replace(sc.controller, gains=str(beside.resolve())))


def check_gains_reference(sc: Scenario) -> None:
    """``controller.gains`` is a preset of ``controller.type`` or an existing gain file.

    Raises:
        ScenarioError: ``<file>: controller.gains = <value>: <reason>``.
    """
    from mjquad.io import gains as gains_mod

    ref = sc.controller.gains
    try:
        path = gains_mod.resolve(sc.controller.type, ref)
    except gains_mod.GainsError as e:
        raise ScenarioError(f"{sc.source}: {SchemaError('controller.gains', ref, str(e))}") \
            from None
    if not _holds(path.is_file):
        where = ("" if Path(ref).is_absolute() else
                 " (looked in the working directory and in the scenario's folder)")
        why = ("is a folder, expected a gain file" if _holds(path.is_dir)
               else "no such gain file" + where)
        raise ScenarioError(f"{sc.source}: {SchemaError('controller.gains', ref, why)}")
