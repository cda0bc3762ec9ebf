"""Scenario files: every built-in one parses; every bad-input class gives one clear line."""

from pathlib import Path

import pytest

from mjquad.io import scenario
from mjquad.resources import scenario_dir

BUILT_IN = sorted(p.stem for p in scenario_dir().glob("*.toml"))


@pytest.mark.parametrize("name", BUILT_IN)
def test_built_in_scenarios_parse(name):
    sc = scenario.load(name)
    assert sc.name == name
    assert sc.duration_s > 0


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


BAD = [
    ('name = "x"\nbogus = 1\n', "bogus = 1: unknown key"),
    ('[physics]\ntimestep = 0.001\n', "physics.timestep = 0.001: unknown key"),
    ('[physics]\ntimestep_s = "fast"\n', "physics.timestep_s = 'fast': must be a number > 0"),
    ('[physics]\ntimestep_s = -0.001\n', "physics.timestep_s = -0.001: must be a number > 0"),
    ('[physics]\ntimestep_s = 0.002\ncontrol_timestep_s = 0.005\n',
     "physics.control_timestep_s = 0.005: must be an integer multiple"),
    ('[team]\nsize = 0\n', "team.size = 0: must be an integer >= 1"),
    ('[team]\nsize = 2.5\n', "team.size = 2.5: must be an integer >= 1"),
    ('[team]\nsize = 2\nleader = 2\n', "team.leader = 2: must be < team.size = 2"),
    ('[controller]\ntype = "lqr"\n', "controller.type = 'lqr': must be one of pid, backstepping"),
    ('[mission]\nstart_m = [1, 2, 3]\n', "mission.start_m = [1, 2, 3]: must be a list of 2"),
    ('[mission]\naltitude_m = true\n', "mission.altitude_m = true: must be a number > 0"),
    ('[[obstacles]]\nshape = "cone"\ncenter_m = [0, 0, 1]\nsize_m = [1, 2]\n',
     "obstacles[0].shape = 'cone': must be one of box, cylinder"),
    ('[[obstacles]]\nshape = "box"\ncenter_m = [0, 0, 1]\nsize_m = [1, 2]\n',
     "obstacles[0].size_m = [1, 2]: a box needs 3 sizes"),
    ('[[obstacles]]\nshape = "box"\ncenter_m = [0, 0, 1]\n',
     "obstacles[0] = {shape = 'box', center_m = [0, 0, 1]}: missing key(s) size_m"),
    ('[wind]\nkind = "gusts"\nspeed_mps = 5\nperiod_s = 1\nduration_s = 2\n',
     "wind.duration_s = 2.0: must not exceed wind.period_s = 1.0"),
    ('[wind]\ndirection = [0, 0]\n', "wind.direction = [0, 0]: must not be the zero vector"),
    ('duration_s = 10\n[[failures]]\ndrone = 3\nat_s = 1\n',
     "failures[0].drone = 3: must be < team.size = 1"),
    ('physics = 3\n', "physics = 3: must be a table"),
    ('[team]\nsize = 5\nformation = "diamond"\n',
     "team.formation = 'diamond': formation 'diamond' holds exactly 4 drones, got 5"),
    ('[team]\nsize = 3\nformation = "hexagon"\n', "team.formation = 'hexagon': must be one of"),
    ('[team]\nsize = 2\nformation = "custom"\noffsets_m = [[0, 0]]\n',
     "team.offsets_m = [[0.0, 0.0, 0.0]]: needs one offset per drone (team.size = 2)"),
    ('[comms]\nloss = 1.5\n', "comms.loss = 1.5: must be < 1"),
    ('[comms]\nlatency_s = 1.0\ntimeout_s = 0.5\n',
     "comms.timeout_s = 0.5: must exceed comms.latency_s = 1.0"),
    ('[[reconfigure]]\nat_s = 5\nformation = "star"\n',
     "reconfigure[0].formation = 'star': must be one of"),
    ('[physics\n', "invalid TOML"),
    ('bogus = true\n', "bogus = true: unknown key (known: name, description, duration_s, seed, "
     "physics, controller, team, mission, safety, sensors, wind, comms, obstacles, failures, "
     "reconfigure)"),
    ('[physics]\nintegrator = "RK4"\n',
     "physics.integrator = 'RK4': must be one of Euler, implicitfast, implicit"),
    ('[wind]\nkind = "hurricane"\n',
     "wind.kind = 'hurricane': must be one of none, constant, gusts, turbulence"),
    ('[wind]\ndirection = [0, 0, 0]\n', "wind.direction = [0, 0, 0]: must not be the zero vector"),
    ('[wind]\nkind = "constant"\n', "wind.speed_mps = 0.0: must be > 0 for wind.kind = 'constant'"),
    ('obstacles = 3\n', "obstacles = 3: must be an array of tables ([[obstacles]])"),
    ('obstacles = [3]\n', "obstacles[0] = 3: must be a table"),
    ('[[obstacles]]\nshape = "cylinder"\ncenter_m = [30, 0, 0.5]\nsize_m = [1, 2]\n',
     "obstacles[0].center_m = [30.0, 0.0, 0.5]: puts the obstacle below the floor"),
    ('duration_s = 10\n[[failures]]\ndrone = 0\n',
     "failures[0] = {drone = 0}: missing key(s) at_s"),
    ('[mission]\nwaypoints_m = [[1, 2, 3]]\n',
     "mission.waypoints_m = [[1, 2, 3]]: item 0 must be a list of 2 numbers"),
    ('source = "x"\n', "source = 'x': unknown key"),
]


@pytest.mark.parametrize("text,message", BAD)
def test_bad_input_names_file_key_and_value(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(scenario.ScenarioError) as err:
        scenario.load(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(str(path))
    assert message in msg


def test_unknown_scenario_name_lists_the_built_ins():
    with pytest.raises(scenario.ScenarioError, match="unknown scenario 'nope'.*hover"):
        scenario.load("nope")


def test_missing_file():
    with pytest.raises(scenario.ScenarioError, match="no such file"):
        scenario.load("/nonexistent/x.toml")


def test_two_vectors_get_z_zero_and_numbers_become_floats(tmp_path):
    path = _write(tmp_path, '[team]\nsize = 2\nformation = "custom"\nspacing_m = 8\n'
                  'offsets_m = [[0, 0], [-10, 5, 1]]\n'
                  '[wind]\nkind = "constant"\nspeed_mps = 3\ndirection = [1, 1]\n')
    sc = scenario.load(path)
    assert sc.team == scenario.Team(2, 0, "custom", 8.0, ((0.0, 0.0, 0.0), (-10.0, 5.0, 1.0)))
    assert sc.wind.direction == (1.0, 1.0, 0.0) and type(sc.wind.speed_mps) is float
    assert sc.name == "bad" and sc.source == str(path)


def test_from_dict_defaults():
    sc = scenario.from_dict({})
    assert sc == scenario.Scenario(name="scenario")
    assert sc.source == "<memory>"
