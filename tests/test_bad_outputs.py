"""Bad command lines about outputs and options, as a user types them: each is exit 2 with one
stderr line naming the flag (or file and key) and the value, before anything flies."""

from __future__ import annotations

import pytest

from mjquad import cli

LONG = "a" * 300  # longer than a file name may be (ENAMETOOLONG)


def _one_line_error(args: list, capsys) -> str:
    rc = cli.main([str(a) for a in args])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert err.startswith("mjquad: error: "), err
    return err


@pytest.fixture
def hover(tmp_path):
    path = tmp_path / "h.toml"
    path.write_text("duration_s = 0.2\n")
    return path


@pytest.mark.parametrize(("args", "expect"), [
    (["simulate", "--no-record", "--metrics", f"{LONG}.json"], "(--metrics): File name too long"),
    (["simulate", "--out", f"{LONG}.rrd"], "(--out): File name too long"),
    (["sweep", "--seeds", "1", "--out", LONG], "--out = a"),
    (["tune", "--controller", "pid", "--out", f"{LONG}.toml"], "(--out): File name too long"),
    (["compare", "--png", f"{LONG}.png"], "(--png): File name too long"),
    (["report", "--quick", "--out", LONG], "--out = a"),
])
def test_an_output_name_too_long_is_one_line(args, expect, hover, tmp_path, capsys,
                                             monkeypatch):
    monkeypatch.chdir(tmp_path)
    if args[0] not in ("report", "tune"):
        args = [args[0], "--scenario", hover, *args[1:]]
    err = _one_line_error(args, capsys)
    assert expect in err, err


def test_render_output_name_too_long(tmp_path, capsys):
    err = _one_line_error(["render", tmp_path / "x.npz", "--out", tmp_path / f"{LONG}.gif"],
                          capsys)
    assert "(--out): File name too long" in err


@pytest.mark.parametrize("flag, value", [("--out", "x.rrd"), ("--record-rate", "5")])
def test_recording_options_with_no_record_are_refused(flag, value, hover, tmp_path, capsys):
    err = _one_line_error(["simulate", "--scenario", hover, "--no-record", flag, value,
                           "--metrics", tmp_path / "m.json"], capsys)
    assert f"{flag} given with --no-record: nothing is recorded" in err
    assert not (tmp_path / "m.json").exists()


def test_result_and_metrics_are_compared_as_written(hover, tmp_path, capsys):
    """``--result r`` is written to r.npz: naming r.npz for the metrics too is a clash."""
    err = _one_line_error(["simulate", "--scenario", hover, "--no-record",
                           "--result", tmp_path / "r", "--metrics", tmp_path / "r.npz"], capsys)
    assert f"--result = {tmp_path / 'r.npz'}: is also the --metrics file" in err


@pytest.mark.parametrize("where", ["/proc"])
def test_a_folder_that_refuses_new_files_is_found_before_the_run(where, hover, capsys):
    """``os.access`` says yes on this virtual file system (as root); a real open does not."""
    err = _one_line_error(["simulate", "--scenario", hover, "--no-record",
                           "--metrics", f"{where}/mjquad-test.json"], capsys)
    assert f"cannot write {where}/mjquad-test.json (--metrics)" in err


def test_a_scenario_preset_of_another_controller_names_file_and_key(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('duration_s = 0.2\n[controller]\ntype = "pid"\ngains = "paper_rate"\n')
    err = _one_line_error(["simulate", "--scenario", path, "--no-record", "--controller",
                           "backstepping", "--metrics", tmp_path / "m.json"], capsys)
    assert f"{path}: controller.gains = 'paper_rate': unknown backstepping gains preset" in err
    assert "(flown by --controller backstepping)" in err


def test_fit_thrust_names_a_folder_and_a_binary_table(tmp_path, capsys):
    err = _one_line_error(["fit-thrust", "--table", tmp_path], capsys)
    assert f"{tmp_path}: is a folder, expected a CSV file" in err
    binary = tmp_path / "t.csv"
    binary.write_bytes(b"rpm,thrust_n\n\xc6\x00\xff\n")
    err = _one_line_error(["fit-thrust", "--table", binary], capsys)
    assert f"{binary}: cannot read: not UTF-8 text (byte 0xc6 at offset 13)" in err


def test_sweep_refuses_an_empty_file_and_a_departure_after_the_end(tmp_path, capsys):
    empty = tmp_path / "e.toml"
    empty.write_text("# nothing\n")
    err = _one_line_error(["sweep", "--scenario", empty, "--seeds", "1", "--out",
                           tmp_path / "sw", "--quiet"], capsys)
    assert f"{empty}: empty scenario: the file has no keys" in err
    path = tmp_path / "wp.toml"
    path.write_text("duration_s = 2.0\n[mission]\nwaypoints_m = [[10, 0]]\ndepart_s = 1.0\n")
    err = _one_line_error(["sweep", "--scenario", path, "--seeds", "1", "--out",
                           tmp_path / "sw", "--quiet", "--set", "mission.depart_s=1000"], capsys)
    assert "mission.depart_s = 1000.0: must be before duration_s = 2.0" in err
    assert "(scenario overridden with mission.depart_s=1000)" in err


def test_a_bad_gain_file_is_named_with_the_flag_or_the_key_that_chose_it(tmp_path, capsys):
    bad = tmp_path / "g.toml"
    bad.write_text("[pid]\nK = 1\n")
    scen = tmp_path / "s.toml"
    scen.write_text(f'duration_s = 0.2\n[controller]\ngains = "{bad}"\n')
    err = _one_line_error(["simulate", "--scenario", scen, "--no-record", "--metrics",
                           tmp_path / "m.json"], capsys)
    assert f"{scen}: controller.gains = '{bad}': {bad}: pid.K = 1: must be a list" in err
    err = _one_line_error(["simulate", "--scenario", scen, "--no-record", "--gains",
                           tmp_path / "nope.toml", "--metrics", tmp_path / "m.json"], capsys)
    assert f"--gains = '{tmp_path / 'nope.toml'}': " in err and "no such gain file" in err


def test_tune_refuses_a_seed_beyond_32_bits(tmp_path, capsys):
    err = _one_line_error(["tune", "--controller", "pid", "--seed", str(2**40), "--out",
                           tmp_path / "g.toml"], capsys)
    assert "--seed = 1099511627776: must be an integer in 0 .. 4294967295" in err


def test_fit_thrust_quotes_the_thrust_a_relative_fit_cannot_take(tmp_path, capsys):
    table = tmp_path / "t.csv"
    table.write_text("rpm,thrust_n\n1000,0.1\n2000,-1\n3000,1.2\n4000,2.0\n")
    err = _one_line_error(["fit-thrust", "--table", table], capsys)
    assert f"{table}: thrust_n = -1 at rpm = 2000: a relative fit needs every thrust_n > 0" in err


def test_the_default_departure_never_trips_the_rule(tmp_path, capsys):
    """A short run with a route but no depart_s (default 5 s) just takes off: it flies."""
    path = tmp_path / "short.toml"
    path.write_text("duration_s = 3.0\n[mission]\nwaypoints_m = [[10, 0]]\n")
    rc = cli.main(["simulate", "--scenario", str(path), "--no-record", "--quiet",
                   "--metrics", str(tmp_path / "m.json"), "--result", str(tmp_path / "r.npz")])
    assert rc == 0, capsys.readouterr().err
