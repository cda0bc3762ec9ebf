"""The schema layer: the generic loader on toy classes, the scenario and gains declarations."""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass

import pytest

from mjquad.control.registry import CONTROLLERS
from mjquad.io import gains, scenario, schema
from mjquad.io.schema import (
    SchemaError,
    count,
    internal,
    key,
    list_of,
    non_negative,
    one_of,
    positive,
    section,
    tables,
    text,
    vector,
)
from mjquad.physics.arena import INTEGRATORS
from mjquad.physics.wind import WIND_KINDS
from mjquad.resources import resource, scenario_dir
from mjquad.state import Obstacle
from mjquad.team.formation import SHAPES

# ---------------------------------------------------------------------------------- toy schema


@dataclass(frozen=True)
class Inner:
    gain_hz: float = key(1.0, check=positive, unit="1/s", doc="A gain")


@dataclass(frozen=True)
class Item:
    at_s: float = key(check=non_negative, unit="s", doc="When")
    label: str = key("", check=text, doc="A tag")


@dataclass(frozen=True)
class Toy:
    n: int = key(1, check=count, doc="How many")
    rate_hz: float = key(10.0, check=positive, unit="1/s", doc="A rate")
    point_m: tuple[float, float, float] = key((0.0, 0.0, 0.0), check=vector((2, 3)), pad=True,
                                              unit="m", doc="A point (x, y[, z])")
    path_m: tuple[tuple[float, float], ...] = key((), check=list_of(vector(2)), unit="m",
                                                   doc="Points (x, y)")
    inner: Inner = section(Inner, doc="A nested table")
    items: tuple[Item, ...] = tables(Item, doc="An array of tables")
    origin: str = internal("<memory>", doc="Not a key")


@dataclass(frozen=True)
class Plain:  # like the gains dataclasses: no metadata, checks inferred from the types
    reading: str
    K: tuple[float, float, float]
    kp: float = 1.0


def _msg(cls, raw, **kw) -> str:
    with pytest.raises(SchemaError) as err:
        schema.load(cls, raw, **kw)
    return str(err.value)


def test_defaults_and_coercion():
    assert schema.load(Toy, {}) == Toy()
    t = schema.load(Toy, {"rate_hz": 5, "point_m": [1, 2], "path_m": [[1, 2], [3.5, 4]]})
    assert t.rate_hz == 5.0 and type(t.rate_hz) is float
    assert t.point_m == (1.0, 2.0, 0.0) and all(type(x) is float for x in t.point_m)
    assert t.path_m == ((1.0, 2.0), (3.5, 4.0)) and type(t.path_m[0]) is tuple
    assert schema.load(Toy, {"point_m": [1, 2, 3]}).point_m == (1.0, 2.0, 3.0)
    assert schema.load(Toy, {}, defaults={"origin": "f.toml"}).origin == "f.toml"


def test_unknown_key_lists_the_known_ones():
    assert _msg(Toy, {"bogus": 1}) == \
        "bogus = 1: unknown key (known: n, rate_hz, point_m, path_m, inner, items)"
    assert _msg(Toy, {"origin": "x"}).startswith("origin = 'x': unknown key")
    assert _msg(Toy, {"inner": {"gain": True}}) == "inner.gain = true: unknown key (known: gain_hz)"


def test_wrong_type_and_range():
    assert _msg(Toy, {"rate_hz": "fast"}) == "rate_hz = 'fast': must be a number > 0"
    assert _msg(Toy, {"rate_hz": -1}) == "rate_hz = -1: must be a number > 0"
    assert _msg(Toy, {"n": True}) == "n = true: must be an integer >= 1"
    assert _msg(Toy, {"n": 2.5}) == "n = 2.5: must be an integer >= 1"
    assert _msg(Toy, {"point_m": [1]}) == "point_m = [1]: must be a list of 2 or 3 numbers"
    assert _msg(Toy, {"path_m": [[1, 2], [3]]}) == \
        "path_m = [[1, 2], [3]]: item 1 must be a list of 2 numbers"


def test_nested_table():
    assert schema.load(Toy, {"inner": {"gain_hz": 2}}).inner == Inner(2.0)
    assert _msg(Toy, {"inner": 3}) == "inner = 3: must be a table"
    assert _msg(Toy, {"inner": {"gain_hz": 0}}) == "inner.gain_hz = 0: must be a number > 0"


def test_array_of_tables():
    t = schema.load(Toy, {"items": [{"at_s": 1}, {"at_s": 2.5, "label": "b"}]})
    assert t.items == (Item(1.0), Item(2.5, "b")) and type(t.items[0].at_s) is float
    assert _msg(Toy, {"items": 3}) == "items = 3: must be an array of tables ([[items]])"
    assert _msg(Toy, {"items": [3]}) == "items[0] = 3: must be a table"
    assert _msg(Toy, {"items": [{"at_s": -1}]}) == "items[0].at_s = -1: must be a number >= 0"
    assert _msg(Toy, {"items": [{"at_s": 1}, {"label": "b", "x": {"y": 1}}]}) == \
        "items[1].x = {y = 1}: unknown key (known: at_s, label)"


def test_missing_required_key():
    assert _msg(Toy, {"items": [{"at_s": 1}, {"label": "b"}]}) == \
        "items[1] = {label = 'b'}: missing key(s) at_s"
    assert _msg(Plain, {"kp": 2}, path="plain") == \
        "plain = {kp = 2}: missing key(s) reading, K"
    assert schema.load(Plain, {"K": [1, 2, 3]}, defaults={"reading": "r"}) == \
        Plain("r", (1.0, 2.0, 3.0))


def test_into_builds_a_type_without_metadata():
    @dataclass(frozen=True)
    class Doc:
        obstacles: tuple[Obstacle, ...] = tables(scenario.ObstacleKeys, into=Obstacle, doc="x")

    d = schema.load(Doc, {"obstacles": [{"shape": "box", "center_m": [1, 2, 3],
                                         "size_m": [1, 1, 1]}]})
    assert d.obstacles == (Obstacle("box", (1.0, 2.0, 3.0), (1.0, 1.0, 1.0)),)
    assert type(d.obstacles[0]) is Obstacle


def test_checks_inferred_from_types():
    p = schema.load(Plain, {"reading": "eq64", "K": [-1, -2, -3], "kp": 3})
    assert p == Plain("eq64", (-1.0, -2.0, -3.0), 3.0) and type(p.kp) is float
    assert _msg(Plain, {"reading": 1, "K": [1]}) == "reading = 1: must be a string"
    assert _msg(Plain, {"reading": "a", "K": []}) == "K = []: must be a list of numbers"
    assert _msg(Plain, {"reading": "a", "K": [1], "kp": "x"}) == "kp = 'x': must be a number"
    # a wrong length is left to the class's own checks
    assert schema.load(Plain, {"reading": "a", "K": [1, 2]}).K == (1.0, 2.0)


def test_error_attributes_and_show():
    with pytest.raises(SchemaError) as err:
        schema.load(Toy, {"rate_hz": False})
    assert (err.value.key, err.value.value, err.value.reason) == \
        ("rate_hz", False, "must be a number > 0")
    assert schema.show({"a": "x", "b": [1, 2.5], "c": {"d": True}}) == \
        "{a = 'x', b = [1, 2.5], c = {d = true}}"


def test_one_of_reads_a_registry_when_checking():
    names = ["a"]
    check = one_of(lambda: names)
    assert check("b") == "must be one of a"
    names.append("b")
    assert check("b") is None


def test_a_field_without_metadata_or_inferable_type_is_refused():
    @dataclass(frozen=True)
    class Bad:
        x: dict

    with pytest.raises(TypeError, match="Bad.x"):
        schema.keys(Bad)


# ---------------------------------------------------------------------------------- scenario

SECTIONS = [scenario.Physics, scenario.ControllerCfg, scenario.Team, scenario.MissionCfg,
            scenario.Safety, scenario.Sensors, scenario.Wind, scenario.Comms, scenario.Failure,
            scenario.Reconfigure, scenario.ObstacleKeys]


@pytest.mark.parametrize("cls", [*SECTIONS, scenario.Scenario], ids=lambda c: c.__name__)
def test_every_key_is_declared_with_doc_and_check(cls):
    for f in dataclasses.fields(cls):
        meta = f.metadata
        assert isinstance(meta.get("doc"), str) and meta["doc"].strip(), f.name
        if meta.get("internal") or "table" in meta or "tables" in meta:
            continue
        assert callable(meta.get("check")), f.name
        assert isinstance(meta.get("unit"), str), f.name
        if f.default is not dataclasses.MISSING:
            assert meta["check"](_as_toml(f.default)) is None, f"{f.name}: default fails check"


def test_scenario_tables_are_the_section_classes():
    ks = {k.name: k for k in schema.keys(scenario.Scenario)}
    assert [n for n, k in ks.items() if k.kind == "table"] == [
        "physics", "controller", "team", "mission", "safety", "sensors", "wind", "comms"]
    assert {n: k.item for n, k in ks.items() if k.kind == "tables"} == {
        "obstacles": scenario.ObstacleKeys, "failures": scenario.Failure,
        "reconfigure": scenario.Reconfigure}
    assert "source" not in ks


def test_name_lists_come_from_the_registries():
    def reason(cls, name):
        return next(k for k in schema.keys(cls) if k.name == name).check("?")

    assert reason(scenario.ControllerCfg, "type") == f"must be one of {', '.join(CONTROLLERS)}"
    assert reason(scenario.Team, "formation") == f"must be one of {', '.join(SHAPES)}"
    assert reason(scenario.Reconfigure, "formation") == f"must be one of {', '.join(SHAPES)}"
    assert reason(scenario.Physics, "integrator") == f"must be one of {', '.join(INTEGRATORS)}"
    assert reason(scenario.Wind, "kind") == f"must be one of {', '.join(WIND_KINDS)}"
    for gone in ("CONTROLLERS", "WIND_KINDS", "FORMATIONS"):
        assert not hasattr(scenario, gone)


def test_section_docstrings_list_keys_with_units():
    assert "timestep_s: Physics timestep" in scenario.Physics.__doc__
    assert "[s] (default 0.005)." in scenario.Physics.__doc__


def _as_toml(v):
    """A loaded value as TOML writes it (tuples as lists)."""
    return [_as_toml(x) for x in v] if isinstance(v, tuple) else v


def _stored(v):
    """A TOML value as the loader stores it (lists as tuples; 2 == 2.0 compares equal)."""
    return tuple(_stored(x) for x in v) if isinstance(v, list) else v


def _assert_defaults_plus(obj, cls, table):
    """Each key of ``obj`` is the file's value if given, else the declared default."""
    for k in schema.keys(cls):
        got = getattr(obj, k.name)
        if k.kind == "table":
            _assert_defaults_plus(got, k.item, table.get(k.name, {}))
        elif k.kind == "tables":
            entries = table.get(k.name, [])
            assert len(got) == len(entries)
            for g, entry in zip(got, entries, strict=True):
                _assert_defaults_plus(g, k.item, entry)
        else:
            assert got == _stored(table.get(k.name, k.default)), k.name
            if k.type is float:
                assert type(got) is float, k.name


BUILT_IN = sorted(p.stem for p in scenario_dir().glob("*.toml"))


@pytest.mark.parametrize("name", BUILT_IN)
def test_built_in_scenario_is_defaults_plus_file(name):
    path = scenario_dir() / f"{name}.toml"
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    sc = scenario.load(name)
    assert sc.source == str(path)
    _assert_defaults_plus(sc, scenario.Scenario, raw)


def test_built_in_scenarios_explicitly():
    wind = scenario.load("wind")
    assert wind == scenario.Scenario(
        name="wind", description=wind.description, duration_s=60.0, seed=0,
        controller=scenario.ControllerCfg("pid", "default"),
        mission=scenario.MissionCfg(altitude_m=5.0),
        wind=scenario.Wind("gusts", 10.0, (0.0, 0.0, 1.0), 10.0, 2.0), source=wind.source)
    ob = scenario.load("obstacle")
    assert ob.obstacles == (Obstacle("box", (150.0, 4.0, 10.0), (20.0, 30.0, 20.0)),)
    assert ob.team == scenario.Team(3, 0, "wedge", 10.0, ())
    assert ob.mission == scenario.MissionCfg(10.0, 2.0, (0.0, 0.0), ((300.0, 0.0),), 8.0, 0.0)
    fa = scenario.load("failure")
    assert fa.failures == (scenario.Failure(3, 25.0), scenario.Failure(0, 45.0))
    re = scenario.load("reconfigure")
    assert re.reconfigure == (scenario.Reconfigure(25.0, "column"),
                              scenario.Reconfigure(60.0, "diamond"),
                              scenario.Reconfigure(80.0, "box"))


# ---------------------------------------------------------------------------------- gains

PRESETS = sorted((c, p.stem.removeprefix(c + "_")) for c in CONTROLLERS
                 for p in resource("gains").glob(f"{c}_*.toml"))


@pytest.mark.parametrize("controller,preset", PRESETS)
def test_gain_preset_is_defaults_plus_file(controller, preset):
    path = resource("gains") / f"{controller}_{preset}.toml"
    table = tomllib.loads(path.read_text(encoding="utf-8"))[controller]
    g = gains.load(controller, preset)
    assert type(g) is CONTROLLERS[controller].gains_type
    _assert_defaults_plus(g, type(g), table)


def test_gain_preset_explicitly():
    from mjquad.control.backstepping import BacksteppingGains

    assert gains.load("backstepping", "default") == BacksteppingGains(
        variant="bouabdallah", max_tilt_rad=0.35,
        alpha=(10.689, 2.048, 9.535, 3.843, 2.223, 2.177, 3.5, 1.5, 2.0, 0.5, 2.0, 0.5))


GOOD_PID = {"reading": "eq64", "K": [-1, -2, -1], "W": [1, 1, 1], "z_kp": 1, "z_kd": 1,
            "z_ki": 0, "xy_kp": 1, "xy_kd": 1, "xy_ki": 0}


@pytest.mark.parametrize("changes,message", [
    ({"z_kp": "abc"}, "G: pid.z_kp = 'abc': must be a number"),
    ({"K": 3}, "G: pid.K = 3: must be a list of numbers"),
    ({"bogus": 2}, "G: pid.bogus = 2: unknown key (known: reading, K, W, z_kp, z_kd, z_ki, "
                   "xy_kp, xy_kd, xy_ki, max_tilt_rad, z_int_limit_m_s, xy_int_limit_m_s, "
                   "int_band_m)"),
    ({"K": [-1, -2]}, "G: pid K needs 3 values (roll, pitch, yaw), got [-1.0, -2.0]"),
    ({"max_tilt_rad": 2}, "G: pid max_tilt_rad must be in (0, pi/2), got 2.0"),
])
def test_bad_gains_are_one_line(changes, message):
    with pytest.raises(gains.GainsError) as err:
        gains.from_dict("pid", {"pid": {**GOOD_PID, **changes}}, source="G")
    assert str(err.value) == message


@pytest.mark.parametrize("controller, key", [("pid", "z_int_limit_m_s"),
                                             ("pid", "xy_int_limit_m_s"), ("pid", "int_band_m"),
                                             ("backstepping", "int_limit_rad_s")])
def test_negative_integral_bounds_are_refused_in_code_too(controller, key):
    """Gains built in code (not read from a file) are range-checked at construction."""
    base = gains.load(controller, "default")
    with pytest.raises(ValueError, match=rf"^{controller} {key} must be >= 0, got -0.5$"):
        dataclasses.replace(base, **{key: -0.5})
    assert getattr(dataclasses.replace(base, **{key: 0.0}), key) == 0.0  # 0: integral off


def test_gains_missing_keys_and_table():
    with pytest.raises(gains.GainsError) as err:
        gains.from_dict("pid", {"pid": {"K": [1, 2, 3]}}, source="G")
    assert str(err.value) == \
        "G: pid = {K = [1, 2, 3]}: missing key(s) reading, W, z_kp, z_kd, z_ki, xy_kp, xy_kd, xy_ki"
    with pytest.raises(gains.GainsError, match=r"^G: missing table \[backstepping\]$"):
        gains.from_dict("backstepping", {"pid": {}}, source="G")
