"""More bad inputs, as a user writes them: each is exit 2 with one stderr line naming the file,
the key and the value, before anything flies; and unusual but valid inputs that must fly."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from mjquad import cli
from mjquad.io import scenario
from mjquad.resources import resource


def _main(args: list[str], capsys) -> tuple[int, str]:
    rc = cli.main([str(a) for a in args])
    err = capsys.readouterr().err
    return rc, err


def _one_line_error(rc: int, err: str) -> str:
    assert rc == 2, err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert err.startswith("mjquad: error: "), err
    return err


def _simulate(path: Path, tmp_path: Path, *extra) -> list:
    return ["simulate", "--scenario", path, "--no-record", "--quiet",
            "--metrics", tmp_path / "out" / "m.json", "--result", tmp_path / "out" / "r.npz",
            *extra]


# ------------------------------------------------------------------------- scenario files

BAD_SCENARIOS = {
    "tiny_step": ("duration_s = 0.01\n[physics]\ntimestep_s = 1e-300\n"
                  "control_timestep_s = 1e-300\n",
                  "physics.timestep_s = 1e-300: must be >= 1e-06 s"),
    "seed_32bit": ("seed = 4294967296\n", "seed = 4294967296: must be <= 4294967295"),
    "name_path": ("name = '../../x'\n", "name = '../../x': must be usable as a file name"),
    "name_empty": ("name = ''\n", "name = '': must be a non-empty name"),
    "box_of_3": ("[team]\nsize = 3\n[[reconfigure]]\nat_s = 1\nformation = 'box'\n",
                 "reconfigure[0].formation = 'box': cannot hold the team's 3 drones"),
    "fails_twice": ("[team]\nsize = 3\n[[failures]]\ndrone = 1\nat_s = 1\n"
                    "[[failures]]\ndrone = 1\nat_s = 2\n",
                    "failures[1].drone = 1: already fails in failures[0] (at_s = 1)"),
    "offsets_unused": ("[team]\nsize = 2\nformation = 'line'\noffsets_m = [[0, 0], [0, 10]]\n",
                       "team.offsets_m = [[0.0, 0.0, 0.0], [0.0, 10.0, 0.0]]: is only used "
                       "with team.formation = 'custom'"),
    "wind_without_kind": ("[wind]\nspeed_mps = 5\n",
                          "wind.speed_mps = 5: is not used by wind.kind = 'none'"),
    "period_of_constant": ("[wind]\nkind = 'constant'\nspeed_mps = 5\nperiod_s = 3\n",
                           "wind.period_s = 3: is not used by wind.kind = 'constant'"),
    "gusts_too_fast": ("[wind]\nkind = 'gusts'\nspeed_mps = 2\nperiod_s = 1e-9\n"
                       "duration_s = 1e-10\n",
                       "wind.period_s = 1e-09: must be at least physics.control_timestep_s"),
    "direction_underflows": ("[wind]\nkind = 'constant'\nspeed_mps = 2\n"
                             "direction = [1e-300, 0]\n",
                             "wind.direction = [1e-300, 0]: is too short to give a direction"),
    "huge_start": ("[mission]\nstart_m = [1e300, 0]\n",
                   "mission.start_m = [1e+300, 0]: must be a list of 2 numbers (item 0 must be "
                   "a number of magnitude <= 1e+09)"),
    "huge_density": ("[physics]\nair_density_kgpm3 = 1e300\n",
                     "physics.air_density_kgpm3 = 1e+300: must be a number of magnitude"),
    "end_in_obstacle": ("[mission]\nwaypoints_m = [[50, 0]]\n[[obstacles]]\nshape = 'box'\n"
                        "center_m = [50, 0, 5]\nsize_m = [4, 4, 10]\n",
                        "mission.waypoints_m[0] = [50.0, 0.0]: the mission's end is 0.00 m "
                        "from obstacles[0]"),
    "reconfigure_unsorted": ("[team]\nsize = 4\n[[reconfigure]]\nat_s = 2\nformation = 'column'"
                             "\n[[reconfigure]]\nat_s = 1\nformation = 'box'\n",
                             "reconfigure[1].at_s = 1.0: is before reconfigure[0].at_s = 2"),
    "guidance_after_end": ("duration_s = 1\n[physics]\nguidance_timestep_s = 1000\n",
                           "physics.guidance_timestep_s = 1000.0: must not exceed duration_s"),
    "unknown_preset": ("[controller]\ngains = 'fast'\n",
                       "controller.gains = 'fast': unknown pid gains preset 'fast'"),
    "missing_gain_file": ("[controller]\ngains = 'nothere.toml'\n",
                          "controller.gains = 'nothere.toml': no such gain file"),
    "empty": ("", "empty scenario: the file has no keys"),
    "comments_only": ("# nothing here\n\n", "empty scenario: the file has no keys"),
    "duplicate_key": ("seed = 0\nduration_s = 1\nseed = 1\n",
                      "invalid TOML: Cannot overwrite a value (at line 3, column 9): 'seed = 1'"),
    "departs_after_end": ("duration_s = 2\n[mission]\nwaypoints_m = [[10, 0]]\n"
                          "depart_s = 1000\n",
                          "mission.depart_s = 1000.0: must be before duration_s = 2.0"),
}


@pytest.mark.parametrize("name", sorted(BAD_SCENARIOS))
def test_bad_scenario_is_exit_2_naming_key_and_value(name, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text, message = BAD_SCENARIOS[name]
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    err = _one_line_error(*_main(_simulate(path, tmp_path), capsys))
    assert f"{path}: {message}" in err
    assert not (tmp_path / "out" / "m.json").exists()


def test_non_utf8_and_folder_scenarios(tmp_path, capsys):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b"name = 'caf\xe9'\n")
    err = _one_line_error(*_main(_simulate(bad, tmp_path), capsys))
    assert f"{bad}: cannot read: not UTF-8 text (byte 0xe9 at offset 11)" in err
    folder = tmp_path / "scen.toml"
    folder.mkdir()
    err = _one_line_error(*_main(_simulate(folder, tmp_path), capsys))
    assert f"{folder}: is a folder" in err
    err = _one_line_error(*_main(_simulate("", tmp_path), capsys))
    assert "unknown scenario ''" in err


def test_programs_may_still_fly_the_runtime_fallbacks():
    """``from_dict`` (programs, sweeps) keeps accepting what only files are refused."""
    sc = scenario.from_dict({"team": {"size": 3},
                             "reconfigure": [{"at_s": 1.0, "formation": "box"}]})
    assert sc.reconfigure[0].formation == "box"
    # A shape that the team holds once a member has failed passes in a file too.
    doc = {"team": {"size": 5, "formation": "wedge"},
           "failures": [{"drone": 4, "at_s": 0.5}],
           "reconfigure": [{"at_s": 2.0, "formation": "diamond"}]}
    scenario.file_rules(scenario.from_dict(doc), doc)


# ------------------------------------------------------------------------- gain files

def _gains_with(tmp_path: Path, key: str, value: str) -> Path:
    text = resource("gains", "pid_default.toml").read_text()
    lines = [f"{key} = {value}" if ln.startswith(f"{key} =") else ln for ln in text.splitlines()]
    path = tmp_path / f"g_{key}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("key", ["z_int_limit_m_s", "xy_int_limit_m_s", "int_band_m"])
def test_negative_integral_bounds_are_refused(key, tmp_path, capsys):
    g = _gains_with(tmp_path, key, "-1.0")
    err = _one_line_error(*_main(_simulate("hover", tmp_path, "--gains", g), capsys))
    assert f"{g}: pid {key} must be >= 0, got -1.0" in err
    err = _one_line_error(*_main(["tune", "--controller", "pid", "--gains", g, "--quiet",
                                  "--out", tmp_path / "t.toml"], capsys))
    assert f"pid {key} must be >= 0, got -1.0" in err and not (tmp_path / "t.toml").exists()


def test_controller_key_that_is_no_table(tmp_path, capsys):
    g = tmp_path / "g.toml"
    g.write_text("pid = 3\n")
    err = _one_line_error(*_main(_simulate("hover", tmp_path, "--gains", g), capsys))
    assert f"{g}: pid = 3: must be a table" in err


# ------------------------------------------------------------------------- flags and outputs

def test_seed_beyond_32_bits(tmp_path, capsys):
    err = _one_line_error(*_main(_simulate("hover", tmp_path, "--seed", "4294967296"), capsys))
    assert "--seed = 4294967296: must be an integer in 0 .. 4294967295" in err
    err = _one_line_error(*_main(["compare", "--scenario", "hover", "--seed", "4294967296",
                                  "--png", tmp_path / "c.png", "--metrics",
                                  tmp_path / "c.json"], capsys))
    assert "--seed = 4294967296" in err


def test_outputs_never_overwrite_each_other_or_the_scenario(tmp_path, capsys):
    sc = tmp_path / "short.toml"
    sc.write_text("duration_s = 0.5\n")
    same = tmp_path / "same.npz"  # (a --result without .npz is written with it appended)
    err = _one_line_error(*_main(["simulate", "--scenario", sc, "--metrics", same, "--result",
                                  same, "--no-record"], capsys))
    assert f"--result = {same}: is also the --metrics file" in err
    err = _one_line_error(*_main(["simulate", "--scenario", sc, "--metrics", sc, "--result",
                                  tmp_path / "r.npz", "--no-record"], capsys))
    assert f"--metrics = {sc}: is also the scenario file" in err
    assert sc.read_text() == "duration_s = 0.5\n"
    under = sc / "x.rrd"
    err = _one_line_error(*_main(["simulate", "--scenario", sc, "--out", under, "--metrics",
                                  tmp_path / "m.json", "--result", tmp_path / "r.npz"], capsys))
    assert f"cannot write {under} (--out): {sc} is a file, not a folder" in err


def test_compare_checks_everything_before_the_first_flight(tmp_path, capsys):
    sc = tmp_path / "short.toml"
    sc.write_text("duration_s = 0.5\n")
    out = ["--metrics", tmp_path / "c.json", "--quiet"]
    err = _one_line_error(*_main(["compare", "--scenario", sc, "--png", tmp_path / "c.xyz",
                                  *out], capsys))
    assert f"--png = {tmp_path / 'c.xyz'}: unknown figure format '.xyz'" in err
    err = _one_line_error(*_main(["compare", "--scenario", sc, "--controllers", "pid", "pid",
                                  "--png", tmp_path / "c.png", *out], capsys))
    assert "--controllers pid pid: one is given twice" in err
    paper = tmp_path / "paper.toml"  # a preset that only the PID has
    paper.write_text("duration_s = 0.5\n[controller]\ngains = 'paper'\n")
    err = _one_line_error(*_main(["compare", "--scenario", paper, "--png", tmp_path / "c.png",
                                  *out], capsys))
    assert f"{paper}: controller.gains = 'paper': unknown backstepping gains preset" in err
    same = tmp_path / "same.json"
    err = _one_line_error(*_main(["compare", "--scenario", sc, "--png", same, "--metrics",
                                  same, "--quiet"], capsys))
    assert f"--png = {same}: is also the --metrics file" in err
    assert not (tmp_path / "c.json").exists() and not same.exists()


# ------------------------------------------------------------------------- valid, unusual

def _flies(args: list, capsys) -> dict:
    rc, err = _main(args, capsys)
    assert rc == 0, err
    metrics = json.loads(Path(args[args.index("--metrics") + 1]).read_text())
    assert metrics["status"] == "completed"
    return metrics


def test_a_utf8_bom_is_not_an_error(tmp_path, capsys):
    plain = 'name = "bom"\nduration_s = 0.3\n[mission]\naltitude_m = 2.0\n'
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + plain.encode())
    ref = tmp_path / "plain.toml"
    ref.write_text(plain)
    a, b = scenario.load(path), scenario.load(ref)
    assert (a.name, a.duration_s, a.mission) == (b.name, b.duration_s, b.mission)
    _flies(_simulate(path, tmp_path), capsys)


def test_a_slow_controller_records_at_its_own_rate(tmp_path, capsys):
    path = tmp_path / "c20.toml"
    path.write_text("duration_s = 0.5\n[physics]\ntimestep_s = 0.01\n"
                    "control_timestep_s = 0.05\n")
    assert scenario.load(path).physics.record_rate_hz == pytest.approx(20.0, rel=1e-12)
    _flies(_simulate(path, tmp_path), capsys)
    path.write_text("[physics]\ncontrol_timestep_s = 0.05\nrecord_rate_hz = 25\n")
    err = _one_line_error(*_main(_simulate(path, tmp_path), capsys))
    assert "physics.record_rate_hz = 25.0: must be <= the control rate" in err


def test_a_gain_file_beside_the_scenario_is_found_from_anywhere(tmp_path, capsys, monkeypatch):
    here = tmp_path / "experiment"
    here.mkdir()
    shutil.copy(resource("gains", "pid_tuned.toml"), here / "mine.toml")
    path = here / "scn.toml"
    path.write_text("duration_s = 0.3\n[controller]\ngains = 'mine.toml'\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert scenario.load(path).controller.gains == str((here / "mine.toml").resolve())
    _flies(_simulate(path, tmp_path), capsys)


def test_explicit_defaults_of_unused_wind_keys_are_accepted(tmp_path):
    path = tmp_path / "calm.toml"
    path.write_text("[wind]\nkind = 'none'\nspeed_mps = 0\nperiod_s = 10\n")
    assert scenario.load(path).wind.kind == "none"


# ------------------------------------------------------------------------- sweep and render

@pytest.mark.parametrize("args, expect", [
    (["--seeds", "0:100000000000"], "--seeds = 0:100000000000: selects more than 1000000 seeds"),
    (["--seeds", "4294967296"], "--seeds = 4294967296: seeds must be <= 4294967295"),
    (["--seeds", "0:2", "--set", "seed=5"], "--set/--grid seed: the seeds come from --seeds"),
    (["--seeds", "0:2", "--gains", "nope"], "--gains = 'nope': unknown pid gains preset 'nope'"),
    (["--seeds", "0:2", "--set", "controller.gains=nope"],
     "hover.toml: controller.gains = 'nope': unknown pid gains preset 'nope'"),
])
def test_sweep_refuses_bad_seeds_and_gains_before_flying(args, expect, tmp_path, capsys):
    rc, err = _main(["sweep", "--scenario", "hover", *args, "--out", tmp_path / "sw"], capsys)
    assert expect in _one_line_error(rc, err)
    assert not (tmp_path / "sw").exists() or not any((tmp_path / "sw").iterdir())


def test_render_names_a_folder_and_a_file_that_is_no_saved_run(tmp_path, capsys):
    rc, err = _main(["render", tmp_path, "--out", tmp_path / "x.mp4"], capsys)
    assert f"{tmp_path}: is a folder, expected a saved run" in _one_line_error(rc, err)
    junk = tmp_path / "junk.npz"
    junk.write_text("not an archive")
    rc, err = _main(["render", junk, "--out", tmp_path / "x.mp4"], capsys)
    assert f"{junk}: not a saved mjquad result (not a .npz archive)" in _one_line_error(rc, err)


# ------------------------------------------------------------------------- review findings

def test_command_line_gains_override_a_missing_scenario_gain_file(tmp_path, capsys):
    sc = tmp_path / "g1.toml"
    sc.write_text('duration_s = 0.2\n[controller]\ngains = "mine.toml"\n')
    rc, err = _main(_simulate(sc, tmp_path), capsys)
    assert "controller.gains = 'mine.toml': no such gain file" in _one_line_error(rc, err)
    rc, err = _main(_simulate(sc, tmp_path, "--gains", "default"), capsys)
    assert rc == 0, err


def test_mission_end_above_a_low_obstacle_is_allowed(tmp_path):
    """Only obstacles that span the flight altitude can block the leader's end point."""
    base = ("[mission]\naltitude_m = 5\nwaypoints_m = [[80, 0]]\n[[obstacles]]\n"
            'shape = "box"\nsize_m = [4, 4, 2]\ncenter_m = [80, 0, {z}]\n')
    low = tmp_path / "low.toml"
    low.write_text(base.format(z=1))  # top at 2 m, flown over at 5 m
    assert scenario.load(low).obstacles[0].center_m[2] == 1
    tall = tmp_path / "tall.toml"
    tall.write_text(base.format(z=1).replace("[4, 4, 2]", "[4, 4, 12]").replace(
        "[80, 0, 1]", "[80, 0, 6]"))
    with pytest.raises(scenario.ScenarioError, match=r"mission.waypoints_m\[0\] = \[80.0, 0.0\]"
                       r": the mission's end is 0.00 m from obstacles\[0\]"):
        scenario.load(tall)


def test_names_too_long_for_the_file_system_are_one_line_errors(tmp_path, capsys):
    long_gains = tmp_path / "a.toml"
    long_gains.write_text('duration_s = 0.2\n[controller]\ngains = "' + "a" * 300 + '.toml"\n')
    assert "no such gain file" in _one_line_error(*_main(_simulate(long_gains, tmp_path),
                                                         capsys))
    rc, err = _main(_simulate("b" * 300 + ".toml", tmp_path), capsys)
    assert "b" * 50 in _one_line_error(rc, err)
    named = tmp_path / "n.toml"
    named.write_text('name = "' + "c" * 260 + '"\n')
    assert "name = " in _one_line_error(*_main(_simulate(named, tmp_path), capsys))


def test_a_folder_named_like_a_built_in_scenario_does_not_shadow_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "wind").mkdir()
    assert scenario.resolve("wind") == scenario.scenario_dir() / "wind.toml"
    (tmp_path / "mine").mkdir()
    with pytest.raises(scenario.ScenarioError, match=r"^mine: is a folder"):
        scenario.resolve("mine")


def test_a_sweep_may_switch_the_wind_off():
    """A sweep cannot remove a key: ``wind.kind = "none"`` on the wind scenario (whose file
    sets a speed) must be accepted, and fly still air."""
    from mjquad.sweep.job import grid_jobs, materialise

    jobs = grid_jobs("wind", ["pid"], [0], grid=[("wind.kind", ["none", "gusts"])])
    kinds = [materialise(j).scenario().wind.kind for j in jobs]
    assert kinds == ["none", "gusts"]
