"""The Rerun view: what lands in the .rrd (read back through rerun's chunk reader), against
hand-computed placements and the build's own grids and metrics; the layout; bad input; serving."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import rerun.blueprint as rrb
from support.view import (
    BETA,
    BLUEPRINT,
    DRIVER_EVENT,
    DRIVER_TEXT,
    LASER_INCREMENT,
    S1_RANGE,
    S2_RANGE,
    SONAR_MAX,
    T0,
    S,
    Variant,
    read_rrd,
    robot_pose,
    scan_stamps,
    sonar_message,
    sonar_stamps,
    write_fixture,
)

from analysis import BuildConfig, build_maps
from analysis.align import blueprint_on
from analysis.match import match_grids
from analysis.outputs import ProbabilityGrid
from analysis.table1 import table1_rows
from analysis.view import ViewPlan, spawn_view, write_view
from analysis.view.layout import Clock
from analysis.view.log_grids import UNKNOWN_CLASS, fused_boxes, image_placement
from analysis.view.serve import check_port_free, start_web_viewer
from dflog.app.cli import main
from dflog.errors import DflogError, RecordingError
from dflog.recording.writer import RecordingWriter
from dflog.world.blueprint import GridFrame, parse_blueprint

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "recordings" / "env1" / "env1.mcap"
RERUN = str(Path(sys.executable).parent / "rerun")
GRIDS = ("sonar", "laser", "conventional", "df_sonar", "df_laser", "fused")


@pytest.fixture(scope="module")
def fixture_view(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("view")
    recording = write_fixture(folder / "drive.mcap")
    out = folder / "drive.rrd"
    write_view(recording, out)
    return recording, out


@pytest.fixture(scope="module")
def entities(fixture_view: tuple[Path, Path]) -> dict:
    return read_rrd(fixture_view[1])


def view_names(layout: rrb.Blueprint) -> list[str]:
    """Names of every view of a layout, depth first."""
    names, stack = [], [layout.root_container]
    while stack:
        node = stack.pop(0)
        if isinstance(node, rrb.Container):
            stack[:0] = list(node.contents)
        else:
            names.append(node.name)
    return names


def notes_of(entities: dict) -> list[str]:
    if "/log/notes" not in entities:
        return []
    return [text for (text,) in entities["/log/notes"].column("TextLog:text")]


# -- the file -----------------------------------------------------------------------------------


def test_rerun_verifies_the_file(fixture_view: tuple[Path, Path]) -> None:
    done = subprocess.run([RERUN, "rrd", "verify", str(fixture_view[1])], capture_output=True,
                          text=True, check=False)
    assert done.returncode == 0, done.stderr


def test_every_temporal_entity_is_on_time_and_step_and_none_on_log_time(entities: dict) -> None:
    expected = {"/world/laser", "/world/sonar/s1", "/world/sonar/s2", "/world/robot",
                "/world/trajectory", "/world/fused_3d/cells", "/sonar_range/s1",
                "/sonar_range/s2", "/log/events", "/metrics/table1/N/df",
                *(f"/world/maps/{g}/cells" for g in GRIDS),
                *(f"/metrics/match/{g}" for g in GRIDS)}
    temporal = {path for path, data in entities.items() if data.temporal}
    assert expected <= temporal
    for path in temporal:
        assert entities[path].timelines == {"time", "step"}, path


# -- raw readings -------------------------------------------------------------------------------


def test_laser_points_are_where_the_scan_put_them(entities: dict) -> None:
    laser = entities["/world/laser"]
    stamps = scan_stamps()
    assert laser.times_ns() == stamps.tolist()
    x0 = 1.0 + 0.5 * 0.05  # the robot at the first scan; the laser 0.1 m ahead, facing +y
    sin, cos = math.sin(LASER_INCREMENT), math.cos(LASER_INCREMENT)
    first = np.array(laser.at("Points2D:positions", int(stamps[0])))
    np.testing.assert_allclose(first, [[x0 + 1.0 * sin, 1.1 + 1.0 * cos], [x0, 2.6],
                                       [x0 - 2.0 * sin, 1.1 + 2.0 * cos]], atol=1e-6)
    # the 4th scan's front step is NaN: two points, no stand-in
    fourth = np.array(laser.at("Points2D:positions", int(stamps[3])))
    assert fourth.shape == (2, 2)
    np.testing.assert_allclose(fourth[:, 0], [1.175 + sin, 1.175 - 2 * sin], atol=1e-6)


def test_sonar_cones_open_at_the_sensor_and_close_with_the_range_arc(entities: dict) -> None:
    s1, s2 = entities["/world/sonar/s1"], entities["/world/sonar/s2"]
    t1, t2 = sonar_stamps("sonar_s1"), sonar_stamps("sonar_s2")
    x = 1.0 + 0.5 * 0.02  # robot x at s1's first reading
    (cone,) = s1.at("LineStrips2D:strips", int(t1[0]))
    cone = np.array(cone)
    assert cone.shape == (11, 2)
    np.testing.assert_allclose(cone[0], [x, 1.1], atol=1e-6)
    np.testing.assert_allclose(cone[-1], [x, 1.1], atol=1e-6)
    np.testing.assert_allclose(cone[5], [x, 1.1 + S1_RANGE], atol=1e-6)
    np.testing.assert_allclose(cone[1], [x + S1_RANGE * math.sin(BETA),
                                         1.1 + S1_RANGE * math.cos(BETA)], atol=1e-6)
    assert s1.at("LineStrips2D:strips", int(t1[4])) == []          # NaN: nothing drawn
    (no_echo,) = s1.at("LineStrips2D:strips", int(t1[5]))          # no echo: the maximum range
    np.testing.assert_allclose(no_echo[5], [1.0 + 0.5 * 0.52, 1.1 + SONAR_MAX], atol=1e-5)
    # s2 sits 0.1 m to the robot's left (-x here) and looks further left
    (cone,) = s2.at("LineStrips2D:strips", int(t2[0]))
    x = 1.0 + 0.5 * 0.07
    np.testing.assert_allclose(np.array(cone)[[0, 5]], [[x - 0.1, 1.0],
                                                         [x - 0.1 - S2_RANGE, 1.0]], atol=1e-6)


def test_sonar_ranges_are_time_series_of_the_readings(entities: dict) -> None:
    series = entities["/sonar_range/s1"]
    assert series.times_ns() == sonar_stamps("sonar_s1").tolist()
    values = [v[0] for v in series.column("Scalars:scalars")]
    assert values[:4] == pytest.approx([S1_RANGE] * 4)
    assert math.isnan(values[4]) and values[5] == pytest.approx(SONAR_MAX)


def test_robot_pose_and_trajectory(entities: dict) -> None:
    robot = entities["/world/robot"]
    stamp = T0 + 37 * 10_000_000
    x, y, theta = robot_pose(stamp)
    (translation,) = robot.at("Transform3D:translation", stamp)
    np.testing.assert_allclose(translation, [x, y, 0.0], atol=1e-9)
    (quaternion,) = robot.at("Transform3D:quaternion", stamp)
    np.testing.assert_allclose(quaternion, [0, 0, math.sin(theta / 2), math.cos(theta / 2)],
                               atol=1e-7)
    trajectory = entities["/world/trajectory"]
    assert trajectory.times_ns()[-1] == T0 + 2 * S
    (path,) = trajectory.column("LineStrips2D:strips")[-1]
    path = np.array(path)
    # thinned to one point per 5 cm of path: 1 m driven, 21 points (both ends included)
    np.testing.assert_allclose(path, np.column_stack([np.linspace(1.0, 2.0, 21), np.ones(21)]),
                               atol=1e-6)


def test_events_keep_their_level_and_text(entities: dict) -> None:
    events = entities["/log/events"]
    texts = [text for (text,) in events.column("TextLog:text")]
    assert texts[0] == "dflog.station: begin 0"
    warning = texts.index(f"{DRIVER_EVENT}: {DRIVER_TEXT}")
    assert events.column("TextLog:level")[warning] == ["WARN"]
    assert events.times_ns()[warning] == T0 + S // 2


def test_step_is_the_station_in_a_stop_and_go_recording(entities: dict) -> None:
    assert entities["/world/laser"].steps() == [0] * 10 + [1] * 10
    assert entities["/world/maps/fused/cells"].steps() == [0, 1]


def test_step_counts_readings_without_stations() -> None:
    clock = Clock(np.array([30, 10, 20, 20]))
    assert clock.steps(np.array([5, 10, 19, 20, 30, 99])).tolist() == [0, 1, 1, 3, 4, 4]
    stations = Clock(np.array([1, 2]), [(100, 3), (50, 2)])
    assert stations.steps(np.array([0, 50, 99, 100, 500])).tolist() == [2, 2, 2, 3, 3]


# -- grids and metrics --------------------------------------------------------------------------


def test_grid_cells_equal_the_build(fixture_view: tuple[Path, Path], entities: dict) -> None:
    result = build_maps(fixture_view[0])
    for name in GRIDS:
        cells = entities[f"/world/maps/{name}/cells"]
        (buffer,) = cells.column("SegmentationImage:buffer")[-1]
        (shape,) = cells.column("SegmentationImage:format")[-1]
        image = np.array(buffer, np.uint8).reshape(shape["height"], shape["width"])
        occupancy = result.grids[name].occupancy()
        expected = np.where(occupancy < 0, UNKNOWN_CLASS, occupancy)[::-1]
        np.testing.assert_array_equal(image, expected, err_msg=name)
    # row 0 of the image is the top of the map: the far south-east corner was never seen
    frame = result.grids["laser"].frame
    col, row = frame.cell_of(3.8, -0.8)
    assert image[frame.height - 1 - row, col] == UNKNOWN_CLASS
    laser_cells = entities["/world/maps/laser/cells"]
    (buffer,) = laser_cells.column("SegmentationImage:buffer")[-1]
    laser = np.array(buffer, np.uint8).reshape(frame.height, frame.width)
    col, row = frame.cell_of(1.5, 2.6)  # the front beam's echo, every scan
    assert 50 < laser[frame.height - 1 - row, col] <= 100


def test_metric_series_end_with_the_final_maps_scores(fixture_view: tuple[Path, Path],
                                                      entities: dict) -> None:
    result = build_maps(fixture_view[0])
    blueprint = parse_blueprint(BLUEPRINT, "box-room")
    scores = match_grids(result.grids, blueprint)
    for name in GRIDS:
        series = entities[f"/metrics/match/{name}"].column("Scalars:scalars")
        assert len(series) == 2
        assert series[-1][0] == pytest.approx(scores[name], abs=1e-12)
    rows = table1_rows("drive.mcap", "box-room", result.grids["conventional"].prob,
                       result.grids["fused"].prob, result.grids["fused"].frame,
                       blueprint.samples, blueprint.frame)
    for row in rows:
        block = row["sample"]
        df = entities[f"/metrics/table1/{block}/df"].column("Scalars:scalars")[-1][0]
        conventional = entities[f"/metrics/table1/{block}/conventional"].column(
            "Scalars:scalars")[-1][0]
        assert (df, conventional) == pytest.approx((row["df_mean"], row["conventional_mean"]))


def test_blueprint_raster_and_overlays(fixture_view: tuple[Path, Path], entities: dict) -> None:
    blueprint = parse_blueprint(BLUEPRINT, "box-room")
    frame = blueprint.frame
    raster = blueprint_on(blueprint, frame)
    cells = entities["/world/blueprint/cells"]
    (buffer,) = cells.static_value("SegmentationImage:buffer")
    image = np.array(buffer, np.uint8).reshape(frame.height, frame.width)
    np.testing.assert_array_equal(image, np.where(raster < 0, UNKNOWN_CLASS, raster)[::-1])
    for name in GRIDS:
        strips = entities[f"/world/maps/{name}/blueprint"].static_value("LineStrips2D:strips")
        walls, crate = strips
        assert [tuple(p) for p in walls] == [
            (0.0, 0.0), (3.0, 0.0), (3.0, 3.5), (0.0, 3.5), (0.0, 0.0)]
        # the crate polygon, closed back to its first corner
        assert len(crate) == 5 and tuple(crate[0]) == tuple(crate[-1])


def test_image_placement_puts_each_pixel_on_its_cell() -> None:
    frame = GridFrame(-1.0, 2.0, 0.1, 30, 20)
    placement = image_placement(frame)
    translation = np.array(placement.translation.as_arrow_array().to_pylist()[0])
    scale = placement.scale.as_arrow_array().to_pylist()[0]
    # a half turn about x maps pixel (u, v) to (u, -v); then scale and translate
    u, v = 4.5, 0.5  # the centre of pixel (4, 0): the top row is the grid's last row
    x, y = translation[0] + scale[0] * u, translation[1] - scale[1] * v
    assert (x, y) == pytest.approx(frame.cell_centre(4, frame.height - 1))


def test_fused_boxes_stand_on_occupied_cells_as_tall_as_their_probability() -> None:
    frame = GridFrame(0.0, 0.0, 0.1, 3, 2)
    prob = np.array([[0.9, 0.3, 0.5], [0.6, 0.95, 0.2]])
    known = np.array([[True, True, True], [True, False, True]])
    boxes = fused_boxes(ProbabilityGrid(prob, known, frame))
    centres = np.array(boxes.centers.as_arrow_array().to_pylist())
    halves = np.array(boxes.half_sizes.as_arrow_array().to_pylist())
    # (row 0, col 0) p 0.9 and (row 1, col 0) p 0.6; p 0.95 is not known, p 0.5 not occupied
    np.testing.assert_allclose(centres, [[0.05, 0.05, 0.225], [0.05, 0.15, 0.15]], atol=1e-6)
    np.testing.assert_allclose(halves, [[0.05, 0.05, 0.225], [0.05, 0.05, 0.15]], atol=1e-6)


# -- the layout and what is missing -------------------------------------------------------------


def test_the_default_layout_shows_the_comparison(fixture_view: tuple[Path, Path]) -> None:
    names = view_names(ViewPlan(fixture_view[0]).layout())
    assert names == ["Blueprint (reference)", "Conventional (Stepan approach)", "Fused DF map",
                     "Fused DF map in 3D (Figure 5d)", "Sonar LGM", "Laser LGM", "DF sonar",
                     "DF laser", "Sonar ranges (m)", "MATCH (bits per cell) as the map grows",
                     "Table 1 block means: conventional vs DF", "Events and notes"]


@pytest.mark.parametrize(("variant", "gone_views", "gone_entities", "note"), [
    (Variant(laser=False), {"Laser LGM", "DF laser"}, {"/world/laser", "/world/maps/laser/cells"},
     "no laser channel: the laser, df_laser views are left out"),
    (Variant(sonar=False), {"Sonar LGM", "DF sonar", "Sonar ranges (m)"},
     {"/world/sonar/s1", "/sonar_range/s1", "/world/maps/sonar/cells"},
     "no sonar channel: the sonar, df_sonar views are left out"),
    (Variant(blueprint=False),
     {"Blueprint (reference)", "MATCH (bits per cell) as the map grows",
      "Table 1 block means: conventional vs DF"},
     {"/world/blueprint/cells", "/world/maps/fused/blueprint", "/metrics/match/fused"},
     "no blueprint in the recording: the maps are shown without the blueprint overlay, and "
     "MATCH and Table 1 are not drawn"),
])
def test_a_missing_part_leaves_its_views_out_with_a_note(
        tmp_path: Path, variant: Variant, gone_views: set[str], gone_entities: set[str],
        note: str) -> None:
    recording = write_fixture(tmp_path / "part.mcap", variant)
    out = tmp_path / "part.rrd"
    report = write_view(recording, out)
    names = set(view_names(ViewPlan(recording).layout()))
    assert not names & gone_views
    assert {"Fused DF map", "Events and notes"} <= names
    found = read_rrd(out)
    assert not set(found) & gone_entities
    assert note in report.notes and note in notes_of(found)


def test_sample_blocks_outside_the_grid_leave_table1_out_with_a_note(
        fixture_view: tuple[Path, Path], tmp_path: Path) -> None:
    config = BuildConfig(extent=(0.0, 0.0, 2.5, 2.5), snapshot="station")
    report = write_view(fixture_view[0], tmp_path / "small.rrd", config)
    (note,) = report.notes
    assert note.startswith("Table 1 not drawn: sample block N (row 89, col 30, 2 x 30 blueprint "
                           "cells) lies outside the grid")
    names = view_names(ViewPlan(fixture_view[0], config).layout())
    assert "Table 1 block means: conventional vs DF" not in names
    assert "MATCH (bits per cell) as the map grows" in names
    found = read_rrd(tmp_path / "small.rrd")
    assert not any(path.startswith("/metrics/table1") for path in found)
    assert notes_of(found) == [note]


def test_without_events_or_notes_there_is_no_log_view(tmp_path: Path) -> None:
    recording = write_fixture(tmp_path / "quiet.mcap", Variant(events=False, stations=False))
    names = view_names(ViewPlan(recording).layout())
    assert "Events and notes" not in names and "Fused DF map" in names


def test_a_continuous_recording_snapshots_every_two_seconds_of_readings(tmp_path: Path) -> None:
    recording = write_fixture(tmp_path / "drive.mcap", Variant(stations=False))
    out = tmp_path / "drive.rrd"
    report = write_view(recording, out)
    found = read_rrd(out)
    # snapshot period 2 s over a 2 s track: one at the period, none after the last reading
    assert report.snapshots == 1
    # the first scan (50 ms) follows s1's first reading (20 ms): it is reading 2
    assert found["/world/laser"].steps()[0] == 2
    assert found["/world/maps/fused/cells"].steps() == [58]  # 20 scans + 2 x 19 sonar readings


# -- bad input ----------------------------------------------------------------------------------


def test_output_must_be_an_rrd_in_an_existing_folder(fixture_view: tuple[Path, Path],
                                                     tmp_path: Path) -> None:
    with pytest.raises(DflogError, match=r"out\.txt: expected an output file ending in \.rrd"):
        write_view(fixture_view[0], tmp_path / "out.txt")
    with pytest.raises(DflogError, match="does not exist"):
        write_view(fixture_view[0], tmp_path / "nowhere" / "out.rrd")


def test_dflog_view_writes_beside_the_recording_by_default(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    recording = write_fixture(tmp_path / "drive.mcap")
    assert main(["view", str(recording)]) == 0
    assert (tmp_path / "drive.rrd").stat().st_size > 0
    assert "2 snapshots" in capsys.readouterr().out


def test_dflog_view_reports_bad_input_in_one_line(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["view", str(tmp_path / "missing.mcap")]) == RecordingError.exit_code
    error = capsys.readouterr().err.strip()
    assert "missing.mcap" in error and len(error.splitlines()) == 1
    recording = write_fixture(tmp_path / "drive.mcap")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["view", str(recording), "--serve", "--port", str(port)]) == 2
    error = capsys.readouterr().err.strip()
    assert f"web viewer port {port} on 127.0.0.1 is busy" in error
    assert len(error.splitlines()) == 1


def test_spawning_without_a_display_is_refused_before_any_work(
        fixture_view: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(DflogError, match=r"no display for the native viewer .* \(--serve\)"):
        spawn_view(fixture_view[0])


def test_a_recording_without_poses_is_refused_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    recording = tmp_path / "blind.mcap"
    with RecordingWriter(recording, session={"environment": "test"}) as writer:
        writer.write("/sonar/s1", sonar_message(T0, "sonar_s1", 1.0), T0)
    assert main(["view", str(recording)]) == RecordingError.exit_code
    error = capsys.readouterr().err.strip()
    assert error == ("dflog view: error: blind.mcap: no poses on /pose: expected the robot pose "
                     "(odometry, stations or a corrected track) to map with")
    assert not (tmp_path / "blind.rrd").exists()


# -- serving ------------------------------------------------------------------------------------


def test_the_web_viewer_serves_on_loopback_and_stops(fixture_view: tuple[Path, Path],
                                                     free_ports) -> None:
    web, grpc = (reservation.release() for reservation in free_ports(2))
    viewer = start_web_viewer(fixture_view[1], web_port=web, grpc_port=grpc)
    try:
        assert viewer.url.startswith(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F"
                                     f"127.0.0.1%3A{grpc}%2Fproxy")
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as page:
            assert page.status == 200
    finally:
        viewer.stop()
    assert viewer.process.poll() is not None
    check_port_free("127.0.0.1", web, "web viewer")  # the viewer's own child is gone too
    check_port_free("127.0.0.1", grpc, "gRPC")
    with pytest.raises(DflogError, match="two different ports"):
        start_web_viewer(fixture_view[1], web_port=web, grpc_port=web)


# -- the shipped sample -------------------------------------------------------------------------


def test_the_shipped_sample_session(tmp_path: Path) -> None:
    out = tmp_path / "env1.rrd"
    report = write_view(SAMPLE, out)
    assert report.snapshots == 11 and report.notes == []  # one per station
    done = subprocess.run([RERUN, "rrd", "verify", str(out)], capture_output=True, text=True,
                          check=False)
    assert done.returncode == 0, done.stderr
    found = read_rrd(out)
    assert found["/world/maps/fused/cells"].steps() == list(range(11))


def test_the_live_path_is_the_last_path_the_offline_view_draws() -> None:
    from analysis.sync import PoseTrack
    from analysis.view.log_raw import path_so_far, trajectory_updates

    stamps = np.arange(500, dtype=np.int64) * 10**7
    x = np.cumsum(np.random.default_rng(1).uniform(0.0, 0.01, 500))
    track = PoseTrack(stamps, x, 0.5 * x, np.zeros(500))
    path = path_so_far(track)
    assert np.array_equal(path, trajectory_updates(track)[1][-1])
    assert 20 < len(path) < 500  # thinned to one point per 5 cm of the 2.5 m driven
    assert path[-1].tolist() == pytest.approx([x[-1], 0.5 * x[-1]])
