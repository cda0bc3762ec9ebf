"""Scenario TOML -> frozen, validated dataclasses. Errors name the file, key and value.

Keys are added over releases, never renamed. Unknown keys, wrong types and impossible values
raise :class:`ScenarioError` with one line: ``<file>: <key> = <value>: <reason>``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mjquad.io import tomlfile
from mjquad.resources import scenario_dir
from mjquad.state import Obstacle

CONTROLLERS = ("pid", "backstepping")
WIND_KINDS = ("none", "constant", "gusts", "turbulence")
FORMATIONS = ("line", "column", "wedge", "diamond", "box", "custom")


class ScenarioError(ValueError):
    """A scenario file is unreadable or invalid; ``str(err)`` is the one-line message."""


@dataclass(frozen=True)
class Physics:
    timestep_s: float = 0.005
    control_timestep_s: float = 0.01
    integrator: str = "Euler"
    air_density_kgpm3: float = 1.293
    ground_effect: bool = True
    body_drag: bool = True
    rotor_inertia: bool = True


@dataclass(frozen=True)
class ControllerCfg:
    type: str = "pid"
    gains: str = "default"


@dataclass(frozen=True)
class Team:
    size: int = 1
    leader: int = 0
    formation: str = "line"
    spacing_m: float = 10.0
    offsets_m: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class MissionCfg:
    altitude_m: float = 5.0
    speed_mps: float = 2.0
    start_m: tuple[float, float] = (0.0, 0.0)
    waypoints_m: tuple[tuple[float, float], ...] = ()
    depart_s: float = 5.0
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class Safety:
    zone_radius_m: float = 20.0
    shield_m: float = 10.0
    clearance_m: float = 5.0
    max_speed_mps: float = 5.0
    min_separation_m: float = 2.0
    max_detour_m: float = 150.0


@dataclass(frozen=True)
class Sensors:
    altitude_noise_std_m: float = 0.0
    gyro_noise_std_radps: float = 0.0
    gyro_bias_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Wind:
    kind: str = "none"
    speed_mps: float = 0.0
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    period_s: float = 10.0
    duration_s: float = 2.0


@dataclass(frozen=True)
class Comms:
    latency_s: float = 0.0
    loss: float = 0.0
    timeout_s: float = 0.5


@dataclass(frozen=True)
class Failure:
    drone: int
    at_s: float


@dataclass(frozen=True)
class Reconfigure:
    at_s: float
    formation: str


@dataclass(frozen=True)
class Scenario:
    """One experiment, as written in its TOML file (defaults filled in)."""

    name: str
    description: str = ""
    duration_s: float = 20.0
    seed: int = 0
    physics: Physics = field(default_factory=Physics)
    controller: ControllerCfg = field(default_factory=ControllerCfg)
    team: Team = field(default_factory=Team)
    mission: MissionCfg = field(default_factory=MissionCfg)
    obstacles: tuple[Obstacle, ...] = ()
    safety: Safety = field(default_factory=Safety)
    sensors: Sensors = field(default_factory=Sensors)
    wind: Wind = field(default_factory=Wind)
    comms: Comms = field(default_factory=Comms)
    failures: tuple[Failure, ...] = ()
    reconfigure: tuple[Reconfigure, ...] = ()
    source: str = "<memory>"


# ---------------------------------------------------------------------------------- checks

Check = Callable[[Any], str | None]


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def positive(v: Any) -> str | None:
    return None if _num(v) and v > 0 else "must be a number > 0"


def non_negative(v: Any) -> str | None:
    return None if _num(v) and v >= 0 else "must be a number >= 0"


def number(v: Any) -> str | None:
    return None if _num(v) else "must be a finite number"


def count(v: Any) -> str | None:
    return None if isinstance(v, int) and not isinstance(v, bool) and v >= 1 else \
        "must be an integer >= 1"


def index(v: Any) -> str | None:
    return None if isinstance(v, int) and not isinstance(v, bool) and v >= 0 else \
        "must be an integer >= 0"


def text(v: Any) -> str | None:
    return None if isinstance(v, str) else "must be a string"


def boolean(v: Any) -> str | None:
    return None if isinstance(v, bool) else "must be true or false"


def one_of(options: tuple[str, ...]) -> Check:
    def check(v: Any) -> str | None:
        return None if v in options else f"must be one of {', '.join(options)}"
    return check


def vector(n: int | tuple[int, ...], elem: Check = number) -> Check:
    sizes = (n,) if isinstance(n, int) else n

    def check(v: Any) -> str | None:
        if not isinstance(v, list) or len(v) not in sizes or any(elem(x) for x in v):
            return f"must be a list of {' or '.join(map(str, sizes))} numbers"
        return None
    return check


def list_of(item: Check) -> Check:
    def check(v: Any) -> str | None:
        if not isinstance(v, list):
            return "must be a list"
        for k, x in enumerate(v):
            err = item(x)
            if err:
                return f"item {k} {err}"
        return None
    return check


_SECTIONS: dict[str, dict[str, Check]] = {
    "physics": {"timestep_s": positive, "control_timestep_s": positive,
                "integrator": one_of(("Euler", "implicitfast", "implicit")),
                "air_density_kgpm3": non_negative, "ground_effect": boolean,
                "body_drag": boolean, "rotor_inertia": boolean},
    "controller": {"type": one_of(CONTROLLERS), "gains": text},
    "team": {"size": count, "leader": index, "formation": one_of(FORMATIONS),
             "spacing_m": positive, "offsets_m": list_of(vector((2, 3)))},
    "mission": {"altitude_m": positive, "speed_mps": positive, "start_m": vector(2),
                "waypoints_m": list_of(vector(2)), "depart_s": non_negative, "yaw_deg": number},
    "safety": {"zone_radius_m": positive, "shield_m": positive, "clearance_m": positive,
               "max_speed_mps": positive, "min_separation_m": positive,
               "max_detour_m": positive},
    "sensors": {"altitude_noise_std_m": non_negative, "gyro_noise_std_radps": non_negative,
                "gyro_bias_radps": vector(3)},
    "comms": {"latency_s": non_negative, "loss": non_negative, "timeout_s": positive},
    "wind": {"kind": one_of(WIND_KINDS), "speed_mps": non_negative, "direction": vector((2, 3)),
             "period_s": positive, "duration_s": positive},
}
_TABLES: dict[str, dict[str, Check]] = {
    "obstacles": {"shape": one_of(("box", "cylinder")), "center_m": vector(3),
                  "size_m": vector((2, 3), positive)},
    "failures": {"drone": index, "at_s": non_negative},
    "reconfigure": {"at_s": non_negative, "formation": one_of(FORMATIONS)},
}
_TOP: dict[str, Check] = {"name": text, "description": text, "duration_s": positive,
                          "seed": index}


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
    """Validates a parsed TOML document; see :func:`load`."""

    def fail(key: str, value: Any, reason: str) -> ScenarioError:
        return ScenarioError(f"{source}: {key} = {_show(value)}: {reason}")

    def check_table(prefix: str, table: Any, spec: dict[str, Check]) -> dict[str, Any]:
        if not isinstance(table, dict):
            raise fail(prefix, table, "must be a table")
        for key, value in table.items():
            if key not in spec:
                raise fail(f"{prefix}.{key}", value,
                           f"unknown key (known: {', '.join(spec)})")
            err = spec[key](value)
            if err:
                raise fail(f"{prefix}.{key}", value, err)
        return table

    top = {}
    for key, value in raw.items():
        if key in _SECTIONS or key in _TABLES:
            continue
        if key not in _TOP:
            known = ", ".join([*_TOP, *_SECTIONS, *_TABLES])
            raise fail(key, value, f"unknown key (known: {known})")
        err = _TOP[key](value)
        if err:
            raise fail(key, value, err)
        top[key] = value
    sections = {s: check_table(s, raw.get(s, {}), spec) for s, spec in _SECTIONS.items()}
    tables = {}
    for name, spec in _TABLES.items():
        items = raw.get(name, [])
        if not isinstance(items, list):
            raise fail(name, items, f"must be an array of tables ([[{name}]])")
        tables[name] = [check_table(f"{name}[{k}]", t, spec) for k, t in enumerate(items)]
        for k, t in enumerate(tables[name]):
            missing = [key for key in spec if key not in t]
            if missing:
                raise fail(f"{name}[{k}]", t, f"missing key(s) {', '.join(missing)}")

    def floats(v: list) -> tuple[float, ...]:
        return tuple(float(x) for x in v)

    s = {k: dict(v) for k, v in sections.items()}
    for key in ("timestep_s", "control_timestep_s", "air_density_kgpm3"):
        if key in s["physics"]:
            s["physics"][key] = float(s["physics"][key])
    physics = Physics(**s["physics"])
    team_raw = s["team"]
    if "offsets_m" in team_raw:
        team_raw["offsets_m"] = tuple(
            (*floats(o), 0.0)[:3] if len(o) == 2 else floats(o) for o in team_raw["offsets_m"])
    team = Team(**{k: float(v) if k == "spacing_m" else v for k, v in team_raw.items()})
    m = s["mission"]
    mission = MissionCfg(**{
        k: (floats(v) if k == "start_m" else tuple(floats(w) for w in v) if k == "waypoints_m"
            else float(v)) for k, v in m.items()})
    wind_raw = s["wind"]
    if "direction" in wind_raw:
        d = floats(wind_raw["direction"])
        if math.hypot(*d) == 0:
            raise fail("wind.direction", wind_raw["direction"], "must not be the zero vector")
        wind_raw["direction"] = (*d, 0.0)[:3]
    wind = Wind(**{k: v if k in ("kind", "direction") else float(v) for k, v in wind_raw.items()})
    obstacles = []
    for k, t in enumerate(tables["obstacles"]):
        want = 3 if t["shape"] == "box" else 2
        if len(t["size_m"]) != want:
            raise fail(f"obstacles[{k}].size_m", t["size_m"],
                       f"a {t['shape']} needs {want} sizes "
                       f"({'x, y, z extents' if want == 3 else 'radius, height'})")
        obstacles.append(Obstacle(t["shape"], floats(t["center_m"]), floats(t["size_m"])))
    scenario = Scenario(
        name=top.get("name", default_name),
        description=top.get("description", ""),
        duration_s=float(top.get("duration_s", Scenario.duration_s)),
        seed=int(top.get("seed", 0)),
        physics=physics,
        controller=ControllerCfg(**s["controller"]),
        team=team,
        mission=mission,
        obstacles=tuple(obstacles),
        safety=Safety(**{k: float(v) for k, v in s["safety"].items()}),
        sensors=Sensors(**{k: (floats(v) if isinstance(v, list) else float(v))
                           for k, v in s["sensors"].items()}),
        wind=wind,
        comms=Comms(**{k: float(v) for k, v in s["comms"].items()}),
        failures=tuple(Failure(t["drone"], float(t["at_s"])) for t in tables["failures"]),
        reconfigure=tuple(Reconfigure(float(t["at_s"]), t["formation"])
                          for t in tables["reconfigure"]),
        source=source,
    )
    _cross_checks(scenario, fail)
    return scenario


def _cross_checks(sc: Scenario, fail: Callable[[str, Any, str], ScenarioError]) -> None:
    """Checks that involve several keys."""
    ph = sc.physics
    if ph.timestep_s > 0.01:
        raise fail("physics.timestep_s", ph.timestep_s, "must be <= 0.01 s for the rotor dynamics")
    ratio = ph.control_timestep_s / ph.timestep_s
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise fail("physics.control_timestep_s", ph.control_timestep_s,
                   f"must be an integer multiple of physics.timestep_s = {ph.timestep_s}")
    if ph.control_timestep_s > sc.duration_s:
        raise fail("physics.control_timestep_s", ph.control_timestep_s,
                   f"must not exceed duration_s = {sc.duration_s}")
    t = sc.team
    if t.leader >= t.size:
        raise fail("team.leader", t.leader, f"must be < team.size = {t.size}")
    if t.offsets_m and len(t.offsets_m) != t.size:
        raise fail("team.offsets_m", [list(o) for o in t.offsets_m],
                   f"needs one offset per drone (team.size = {t.size})")
    if t.formation == "custom" and not t.offsets_m:
        raise fail("team.formation", t.formation, "'custom' needs team.offsets_m")
    if t.size > 1000:
        raise fail("team.size", t.size, "must be <= 1000")
    for k, r in enumerate(sc.reconfigure):
        if r.formation == "custom":
            raise fail(f"reconfigure[{k}].formation", r.formation,
                       "reconfiguring to 'custom' is not supported (give a named shape)")
        if r.at_s > sc.duration_s:
            raise fail(f"reconfigure[{k}].at_s", r.at_s, f"is after duration_s = {sc.duration_s}")
    for k, f in enumerate(sc.failures):
        if f.drone >= t.size:
            raise fail(f"failures[{k}].drone", f.drone, f"must be < team.size = {t.size}")
        if f.at_s > sc.duration_s:
            raise fail(f"failures[{k}].at_s", f.at_s, f"is after duration_s = {sc.duration_s}")
    for k, ob in enumerate(sc.obstacles):
        if ob.center_m[2] - (ob.size_m[2] if ob.shape == "box" else ob.size_m[1]) / 2 < -1e-9:
            raise fail(f"obstacles[{k}].center_m", list(ob.center_m),
                       "puts the obstacle below the floor (z - height/2 < 0)")
    if sc.comms.loss >= 1:
        raise fail("comms.loss", sc.comms.loss, "must be < 1 (a probability)")
    if sc.comms.timeout_s <= sc.comms.latency_s:
        raise fail("comms.timeout_s", sc.comms.timeout_s,
                   f"must exceed comms.latency_s = {sc.comms.latency_s}")
    from mjquad.team import formation as fm

    if t.formation != "custom" and not fm.admits(t.formation, t.size):
        try:
            fm.slots(t.formation, t.size, 1.0)
        except fm.FormationError as e:
            raise fail("team.formation", t.formation, str(e)) from None
    if sc.safety.min_separation_m >= t.spacing_m:
        raise fail("safety.min_separation_m", sc.safety.min_separation_m,
                   f"must be below team.spacing_m = {t.spacing_m}")
    if sc.mission.speed_mps >= sc.safety.max_speed_mps:
        raise fail("mission.speed_mps", sc.mission.speed_mps,
                   f"must be below safety.max_speed_mps = {sc.safety.max_speed_mps} (the "
                   "followers need headroom to keep their slots)")
    if sc.wind.kind == "gusts" and sc.wind.duration_s > sc.wind.period_s:
        raise fail("wind.duration_s", sc.wind.duration_s,
                   f"must not exceed wind.period_s = {sc.wind.period_s}")
    if sc.wind.kind != "none" and sc.wind.speed_mps == 0:
        raise fail("wind.speed_mps", sc.wind.speed_mps, f"must be > 0 for wind.kind = "
                   f"{sc.wind.kind!r}")


def _show(value: Any) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)
