"""Tests of the rerun recorder on a small synthetic run: the data, and the blueprint read back
from the ``.rrd`` (its views, their kinds, what each shows and how its eye is placed)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader
from scipy.spatial.distance import pdist

from mjquad.io.blueprint import FOV_Y_DEG, MAP_ASPECT
from mjquad.io.recording import recording_id, write_rrd
from mjquad.io.result import Result, Route, Trajectory
from mjquad.state import Event, Obstacle

N_DRONES = 3
N_SAMPLES = 50
DT_S = 0.02
LEADER_SWAP = 30  # from this sample on, drone 1 leads
STOP = 40  # from this sample on, drone 2's motors are off


def _result(estimates: bool = False) -> Result:
    rng = np.random.default_rng(0)
    T, N = N_SAMPLES, N_DRONES
    t = np.arange(T) * DT_S
    p = np.zeros((T, N, 3))
    p[:, :, 0] = np.arange(N)[None, :] + 0.1 * t[:, None]
    p[:, :, 1] = -0.5 * np.arange(N)[None, :] * t[:, None]
    p[:, :, 2] = np.minimum(t, 0.5)[:, None]
    yaw = 0.2 * t[:, None] * np.ones((1, N))
    q = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=-1)  # w, x, y, z
    p_ref = p.copy()
    p_ref[: T // 2, :, 2] = 0.5  # piecewise constant reference for half the run
    active = np.ones((T, N), dtype=bool)
    active[STOP:, 2] = False
    leader = np.zeros(T, dtype=int)
    leader[LEADER_SWAP:] = 1
    rpm = 5000.0 + 10.0 * rng.standard_normal((T, N, 4))
    est = {}
    if estimates:  # measured: a 0.3 m bias in x; estimated: 0.1 m off in y
        est = {"p_meas_W": p + [0.3, 0.0, 0.0], "p_est_W": p + [0.0, 0.1, 0.0]}
    traj = Trajectory(
        t_s=t, p_W=p, q_WB=q, v_W=np.zeros((T, N, 3)), w_B=np.zeros((T, N, 3)),
        p_ref_W=p_ref, yaw_ref_rad=yaw, u=np.zeros((T, N, 4)), rotor_cmd_rpm=rpm,
        rotor_speed_rpm=rpm, thrust_n=np.ones((T, N, 4)), active=active,
        z_meas_m=p[:, :, 2] + 0.01 * rng.standard_normal((T, N)), slot_W=p + 0.1,
        leader=leader, wind_W=np.ones((T, N, 3)), drag_W=0.1 * np.ones((T, N, 3)), **est)
    return Result(
        scenario="unit", controller="pid", seed=7, status="collision",
        message="drone 2 hit obstacle 1", trajectory=traj,
        events=(Event(t_s=0.2, kind="reconfiguration", drone=None, message="new formation"),
                Event(t_s=0.8, kind="collision", drone=2, message="hit obstacle 1")),
        obstacles=(Obstacle(shape="box", center_m=(2.0, 1.0, 0.5), size_m=(1.0, 0.5, 1.0)),
                   Obstacle(shape="cylinder", center_m=(-1.0, 2.0, 1.0), size_m=(0.3, 2.0))),
        roles=("leader", "follower", "follower"), physics_steps=T * 10,
        physics_timestep_s=0.002, control_timestep_s=DT_S, wall_time_s=0.1,
        route=Route(start_m=(0.0, 0.0), altitude_m=0.5), initial_p_W=p[0],
        zone_radius_m=1.5,
        detours=({"t_s": 0.3, "center_m": [2.0, 0.0], "radius_m": 1.2, "side": 1.0,
                  "direction": [1.0, 0.0], "theta_start": 0.0, "theta_end": math.pi},),
        metrics={"rmse_m": 0.1})


@pytest.fixture(scope="module")
def rrd(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "nested" / "run.rrd"
    returned = write_rrd(_result(), out)
    assert returned == out
    return out


# ------------------------------------------------------------------------------ read back


def _rows(rrd: Path, entity: str, component: str) -> list[tuple[float | None, object]]:
    """(time in s, or None when static; value) of every row of ``entity``'s ``component``."""
    out = []
    for c in RrdReader(rrd).stream().filter(content=entity).to_chunks():
        rb = c.to_record_batch()
        if component not in rb.schema.names:
            continue
        values = rb.column(component).to_pylist()
        if "sim_time" in rb.schema.names:
            ns = rb.column("sim_time").cast(pa.int64()).to_numpy()
            out += [(n / 1e9, v) for n, v in zip(ns, values, strict=True) if v is not None]
        else:
            out += [(None, v) for v in values if v is not None]
    return sorted(out, key=lambda r: -1.0 if r[0] is None else r[0])


def _entities(rrd: Path) -> set[str]:
    return {c.entity_path for c in RrdReader(rrd).stream().to_chunks()}


def _blueprint(rrd: Path) -> tuple[dict, dict, str]:
    """(views by id, containers by id, root container id) of the file's one blueprint.

    A view is {"kind", "name", "origin", "contents", and its properties by archetype}; a
    container is {"kind": 1 tabs, 2 horizontal, 3 vertical, 4 grid, "contents": [ids]}.
    """
    reader = RrdReader(rrd)
    (store,) = reader.blueprints()
    records: dict[str, dict] = {}
    for c in reader.stream(store=store).to_chunks():
        rb = c.to_record_batch()
        rec = records.setdefault(c.entity_path, {})
        for name in rb.schema.names:
            if ":" in name:
                rec[name] = rb.column(name).to_pylist()[-1]
    views, containers = {}, {}
    for path, rec in records.items():
        parts = path.strip("/").split("/")
        if parts[0] == "view" and len(parts) == 2:
            props = {p.split("/")[-1]: r for p, r in records.items()
                     if p.startswith(path + "/")}
            views[parts[1]] = {"kind": rec["ViewBlueprint:class_identifier"][0],
                               "name": rec["ViewBlueprint:display_name"][0],
                               "origin": rec["ViewBlueprint:space_origin"][0],
                               "contents": props.get("ViewContents", {})
                               .get("ViewContents:query"), **props}
        elif parts[0] == "container":
            containers[parts[1]] = {"kind": rec["ContainerBlueprint:container_kind"][0],
                                    "contents": [x.split("/")[1] for x in
                                                 rec["ContainerBlueprint:contents"]]}
    root_bytes = bytes(records["/viewport"]["ViewportBlueprint:root_container"][0])
    root = next(k for k in containers if k.replace("-", "") == root_bytes.hex())
    return views, containers, root


def _tree(views: dict, containers: dict, node: str):
    """The layout as nested tuples: ("h"|"v"|"tabs"|"grid", [children]) or a view's origin."""
    if node in views:
        return views[node]["origin"]
    kind = {1: "tabs", 2: "h", 3: "v", 4: "grid"}[containers[node]["kind"]]
    return (kind, [_tree(views, containers, c) for c in containers[node]["contents"]])


# --------------------------------------------------------------------------------- the data


def test_file_written(rrd: Path) -> None:
    assert rrd.is_file()
    assert rrd.stat().st_size > 0


def test_rrd_verify(rrd: Path) -> None:
    cli = Path(sys.executable).parent / "rerun"
    if not cli.exists():
        pytest.skip(f"rerun CLI not found at {cli}")
    proc = subprocess.run(
        [str(cli), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_pose_samples_read_back(rrd: Path) -> None:
    rows = _rows(rrd, "/world/drones/0", "Transform3D:translation")
    assert len(rows) == N_SAMPLES
    assert len(RrdReader(rrd).blueprints()) == 1


def test_poses_trails_references_and_series_read_back_equal_the_result(rrd: Path) -> None:
    # Every drone's chunk is a slice of one Arrow array built for the whole team: each entity
    # must get its own drone's values, at its own times.
    tr = _result().trajectory
    f32 = np.float32
    for i in range(N_DRONES):
        pose = _rows(rrd, f"/world/drones/{i}", "Transform3D:translation")
        np.testing.assert_allclose([r[0] for r in pose], tr.t_s, atol=1e-9)
        np.testing.assert_array_equal([r[1][0] for r in pose], tr.p_W[:, i].astype(f32))
        quat = _rows(rrd, f"/world/drones/{i}", "Transform3D:quaternion")
        np.testing.assert_array_equal([r[1][0] for r in quat],
                                      tr.q_WB[:, i][:, [1, 2, 3, 0]].astype(f32))
        trail = _rows(rrd, f"/world/trails/{i}", "LineStrips3D:strips")
        assert len(trail) == N_SAMPLES  # 50 planned samples: a vertex at each
        for k, (t, strips) in enumerate(trail):
            assert t == pytest.approx(tr.t_s[k], abs=1e-9)
            np.testing.assert_array_equal(strips[0], tr.p_W[:k + 1, i].astype(f32))
        ref = _rows(rrd, f"/world/references/{i}", "Points3D:positions")
        moved = np.r_[True, np.any(tr.p_ref_W[1:, i] != tr.p_ref_W[:-1, i], axis=1)]
        np.testing.assert_allclose([r[0] for r in ref], tr.t_s[moved], atol=1e-9)
        np.testing.assert_array_equal([r[1][0] for r in ref], tr.p_ref_W[moved, i].astype(f32))
        for a, axis in enumerate("xyz"):
            x = _rows(rrd, f"/plots/{axis}_m/{i}/true", "Scalars:scalars")
            np.testing.assert_array_equal([r[1][0] for r in x], tr.p_W[:, i, a])
        rpm = _rows(rrd, f"/plots/rotor_speed_rpm/{i}/3", "Scalars:scalars")
        np.testing.assert_array_equal([r[1][0] for r in rpm], tr.rotor_speed_rpm[:, i, 2])
    sep = _rows(rrd, "/plots/separation_m", "Scalars:scalars")
    want = [pdist(tr.p_W[k][tr.active[k]]).min() for k in range(N_SAMPLES)]
    np.testing.assert_array_equal([r[1][0] for r in sep], want)


def test_static_drone_shapes_and_colours_per_drone(rrd: Path) -> None:
    from mjquad.io.scene import INACTIVE_RGB, drone_rgb

    def rgba(rgb) -> int:
        r, g, b = (int(x) for x in rgb)
        return (r << 24) | (g << 16) | (b << 8) | 255

    for i in range(N_DRONES):
        (arms,) = _rows(rrd, f"/world/drones/{i}/arms", "Boxes3D:half_sizes")
        assert arms[0] is None and len(arms[1]) == 2  # static, two arms
        (rotors,) = _rows(rrd, f"/world/drones/{i}/rotors", "Ellipsoids3D:centers")
        assert rotors[0] is None and len(rotors[1]) == 4
        (trail_rgb,) = _rows(rrd, f"/world/trails/{i}", "LineStrips3D:colors")
        assert trail_rgb == (None, [rgba(drone_rgb(i))])
        colours = _rows(rrd, f"/world/drones/{i}/arms", "Boxes3D:colors")
        want = [(0.0, [rgba(drone_rgb(i))])]
        if i == 2:  # stopped at sample STOP
            want.append((pytest.approx(STOP * DT_S, abs=1e-9), [rgba(INACTIVE_RGB)]))
        assert colours == want


def test_recording_id_is_deterministic() -> None:
    assert recording_id(_result()) == recording_id(_result())


def test_unknown_obstacle_shape(tmp_path: Path) -> None:
    bad = dataclasses.replace(
        _result(), obstacles=(Obstacle(shape="cone", center_m=(0, 0, 0), size_m=(1.0,)),)
    )
    with pytest.raises(ValueError, match="cone"):
        write_rrd(bad, tmp_path / "bad.rrd")


def test_large_team_plots_first_ten_only(tmp_path: Path) -> None:
    small = _result().trajectory
    arrays = {
        f.name: np.repeat(getattr(small, f.name)[:5, :1], 12, axis=1)
        for f in dataclasses.fields(small)
        if f.name not in ("t_s", "leader")
    }
    team = dataclasses.replace(small, t_s=small.t_s[:5], leader=small.leader[:5], **arrays)
    out = write_rrd(dataclasses.replace(_result(), trajectory=team), tmp_path / "team.rrd")
    paths = _entities(out)
    assert "/world/drones/11" in paths and "/world/drones/11/marker" in paths
    assert "/plots/x_m/9/true" in paths
    assert "/plots/x_m/10/true" not in paths


def test_markers_trails_and_lines_are_sized_in_screen_points(rrd: Path) -> None:
    """UI-point radii are stored negative: a marker, trail or link keeps its size on screen
    at any zoom, so a 0.46 m drone shows on a 300 m map."""
    for entity, comp in [("/world/drones/0/marker", "Points3D:radii"),
                         ("/world/trails/1", "LineStrips3D:radii"),
                         ("/world/links", "LineStrips3D:radii"),
                         ("/world/safety_zone", "LineStrips3D:radii"),
                         ("/world/manoeuvres/0", "LineStrips3D:radii")]:
        radii = [r for _, v in _rows(rrd, entity, comp) for r in v]
        assert radii and all(r < 0 for r in radii), (entity, radii)


def test_marker_labels_follow_the_leader_and_grey_out_a_stopped_drone(rrd: Path) -> None:
    t = np.arange(N_SAMPLES) * DT_S
    labels = {i: dict(_rows(rrd, f"/world/drones/{i}/marker", "Points3D:labels"))
              for i in range(N_DRONES)}
    assert [labels[i][0.0] for i in range(N_DRONES)] == [["0 leader"], ["1"], ["2"]]
    swap = pytest.approx(t[LEADER_SWAP], abs=1e-9)
    at_swap = [next(v for k, v in labels[i].items() if k == swap) for i in range(N_DRONES)]
    assert at_swap == [["0"], ["1 leader"], ["2"]]
    colours = dict(_rows(rrd, "/world/drones/2/marker", "Points3D:colors"))
    stop = next(v for k, v in colours.items() if k == pytest.approx(t[STOP], abs=1e-9))
    assert stop[0] >> 8 == 0x5A5A5A  # RGBA packed: the inactive grey (90, 90, 90)


def test_team_centroid_is_the_mean_of_the_running_drones(rrd: Path) -> None:
    tr = _result().trajectory
    rows = _rows(rrd, "/world/team", "Transform3D:translation")
    assert len(rows) == N_SAMPLES
    for k, (t, v) in enumerate(rows):
        assert t == pytest.approx(tr.t_s[k], abs=1e-9)
        want = tr.p_W[k][tr.active[k]].mean(axis=0)
        # Stored as float32: within a few ulps of the largest coordinate (|p| < 2 m).
        np.testing.assert_allclose(v[0], want, atol=4 * np.finfo(np.float32).eps * 2.0)


def test_estimates_are_logged_beside_the_truth_when_they_differ(tmp_path: Path) -> None:
    out = write_rrd(_result(estimates=True), tmp_path / "est.rrd")
    tr = _result(estimates=True).trajectory
    measured = np.array([v for _, v in _rows(out, "/plots/x_m/0/measured", "Scalars:scalars")])
    np.testing.assert_allclose(measured.ravel(), tr.p_W[:, 0, 0] + 0.3, atol=1e-12)
    err = np.array([v for _, v in _rows(out, "/plots/estimation_error/1/position_m",
                                         "Scalars:scalars")])
    np.testing.assert_allclose(err.ravel(), 0.1, atol=1e-12)
    views, _, _ = _blueprint(out)
    assert "plots/estimation_error" in {v["origin"] for v in views.values()}
    assert "measured" in next(v["name"] for v in views.values() if v["origin"] == "plots/x_m")


def test_perfect_sensors_log_no_estimates(rrd: Path) -> None:
    assert not {p for p in _entities(rrd) if "measured" in p.split("/")[-1]
                or "estimat" in p}


# ---------------------------------------------------------------------------- the blueprint


def test_blueprint_is_laid_out_like_the_papers_figures(rrd: Path) -> None:
    views, containers, root = _blueprint(rrd)
    assert _tree(views, containers, root) == ("h", [
        ("v", ["world", "world"]),
        ("v", ["plots/x_m", "plots/y_m", "plots/z_m",
               ("h", [("tabs", ["plots/separation_m", "plots/formation_error_m"]),
                      ("tabs", ["plots/rotor_speed_rpm", "plots/altitude_measured_m",
                                "plots/wind_mps", "plots/drag_force_n"])]),
               ("tabs", ["events", "run"])]),
    ])
    kinds = {v["origin"]: v["kind"] for v in views.values()}
    assert kinds["world"] == "3D" and kinds["events"] == "TextLog"
    assert kinds["run"] == "TextDocument"
    assert {kinds[f"plots/{a}_m"] for a in "xyz"} == {"TimeSeries"}


def test_every_view_shows_entities_that_exist(rrd: Path) -> None:
    views, _, _ = _blueprint(rrd)
    paths = _entities(rrd)
    for v in views.values():
        under = [p for p in paths if p.startswith("/" + v["origin"])]
        assert under, f"view {v['name']!r}: nothing under /{v['origin']}"
    for i in range(N_DRONES):
        for a in "xyz":
            assert {f"/plots/{a}_m/{i}/true", f"/plots/{a}_m/{i}/reference"} <= paths
    world = {"/world/obstacles/0", "/world/obstacles/1", "/world/safety_zone", "/world/links",
             "/world/manoeuvres/0", "/world/team",
             *(f"/world/{e}" for i in range(N_DRONES)
               for e in (f"trails/{i}", f"drones/{i}/marker"))}
    assert world <= paths, world - paths


def test_map_looks_straight_down_on_everything_flown(rrd: Path) -> None:
    views, _, _ = _blueprint(rrd)
    (m,) = [v for v in views.values() if v["name"].startswith("map")]
    eye = m["EyeControls3D"]
    pos, target = np.array(eye["EyeControls3D:position"][0]), np.array(
        eye["EyeControls3D:look_target"][0])
    assert eye["EyeControls3D:eye_up"][0] == [0.0, 1.0, 0.0]  # +y up on screen
    np.testing.assert_allclose(pos[:2], target[:2], atol=1e-4)  # straight down
    height = pos[2] - target[2]
    # The area flown plus the obstacles' footprints must fit in the view: at the ground the
    # view spans height * tan(fov / 2) up and down, MAP_ASPECT times that sideways.
    r = _result()
    xy = r.trajectory.p_W[..., :2].reshape(-1, 2)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    for o in r.obstacles:
        half = np.array(o.size_m[:2]) / 2 if o.shape == "box" else np.full(2, o.size_m[0])
        lo = np.minimum(lo, np.array(o.center_m[:2]) - half)
        hi = np.maximum(hi, np.array(o.center_m[:2]) + half)
    reach = height * math.tan(math.radians(FOV_Y_DEG / 2))
    assert np.all(np.abs(lo - target[:2]) <= [reach * MAP_ASPECT, reach])
    assert np.all(np.abs(hi - target[:2]) <= [reach * MAP_ASPECT, reach])


def test_3d_eye_follows_the_team(rrd: Path) -> None:
    views, _, _ = _blueprint(rrd)
    (chase,) = [v for v in views.values() if v["kind"] == "3D" and
                "EyeControls3D:tracking_entity" in v.get("EyeControls3D", {})]
    assert chase["EyeControls3D"]["EyeControls3D:tracking_entity"][0].strip("/") == "world/team"


def test_plots_show_the_whole_run(rrd: Path) -> None:
    views, _, _ = _blueprint(rrd)
    t_end_ns = (N_SAMPLES - 1) * DT_S * 1e9
    plots = [v for v in views.values() if v["kind"] == "TimeSeries"]
    assert len(plots) == 9
    for v in plots:
        (span,) = v["TimeAxis"]["TimeAxis:view_range"]
        assert span["start"] == 0 and span["end"] == pytest.approx(t_end_ns, abs=1)
