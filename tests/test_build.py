"""The time-stepped build: placement against a hand-computed oracle, counts, snapshots, refusals,
outputs and their determinism, and one simulated session end to end."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis import BuildConfig, build_maps, iter_build
from analysis.lgm import LogOddsGrid
from analysis.options import ConventionalParams
from analysis.sensor_model import ConeModel, LaserModel
from dflog.app.cli import main
from dflog.errors import ConfigError, DflogError, RecordingError
from dflog.recording.messages import INFO, LaserScan, PoseStamped, Range
from dflog.recording.reader import open_recording
from dflog.recording.writer import RecordingWriter
from dflog.world.blueprint import GridFrame, load_blueprint, load_map_server
from dflog.world.environments import resolve_environment

T0 = 1_700_000_000 * 10**9
S = 10**9
BETA = math.radians(15.0)
SONAR_MAX, SONAR_MIN = 6.4516, 0.1524
# a 9-beam laser: steps 380..388 of 1024 per turn, front step 384
LASER_STEPS = np.arange(380, 389)
LASER_INCREMENT = 2 * math.pi / 1024
RIG = f"""
[rig]
name = "test-rig"
base_frame = "base_link"

[[sonar]]
name = "s1"
frame = "sonar_s1"
x = 0.1
y = 0.0
yaw_deg = 0.0
beta_deg = 15.0
min_range = {SONAR_MIN}
max_range = {SONAR_MAX}

[sonar_firing]
order = ["s1"]
spacing_s = 0.05

[laser]
name = "hokuyo"
frame = "laser"
x = 0.1
y = 0.0
yaw_deg = 0.0
min_range = 0.02
max_range = 5.6
first_step = 380
last_step = 388
front_step = 384
steps_per_turn = 1024
scan_period_s = 0.028

[odometry]
source = "simulated"
"""
EXTENT = (-1.0, -1.0, 3.0, 3.0)


def pose(stamp_ns: int, x: float, y: float, theta: float) -> PoseStamped:
    return PoseStamped.planar(stamp_ns, "map", x, y, theta)


def sonar(stamp_ns: int, range_m: float, frame: str = "sonar_s1") -> Range:
    return Range(stamp_ns, frame, 0, 2 * BETA, SONAR_MIN, SONAR_MAX, range_m)


def scan(stamp_ns: int, ranges: list[float], time_increment: float = 0.028 / 1024) -> LaserScan:
    angles = (LASER_STEPS - 384) * LASER_INCREMENT
    return LaserScan(stamp_ns, "laser", float(angles[0]), float(angles[-1]), LASER_INCREMENT,
                     time_increment, 0.028, 0.02, 5.6, np.array(ranges, np.float32))


def write_recording(path: Path, poses: list[PoseStamped], readings: list[Range | LaserScan] = (),
                    stations: list[tuple[int, str]] = (), rig: str | None = RIG,
                    blueprint: object = None) -> Path:
    """A recording logged in stamp order (log time = stamp)."""
    items = [(p.stamp_ns, "/pose", p) for p in poses]
    items += [(r.stamp_ns, "/scan" if isinstance(r, LaserScan) else "/sonar/s1", r)
              for r in readings]
    with RecordingWriter(path, session={"environment": "test"}, rig_text=rig,
                         blueprint=blueprint) as writer:
        for stamp, text in stations:
            writer.event(stamp, INFO, "dflog.station", text)
        for stamp, topic, message in sorted(items, key=lambda item: item[0]):
            writer.write(topic, message, max(stamp, 0))
    return path


def turning_poses(rate: float = 1.0, seconds: float = 1.0) -> list[PoseStamped]:
    """The robot at the origin turning at ``rate`` rad/s, poses every 10 ms."""
    return [pose(T0 + k * 10**7, 0.0, 0.0, rate * k * 0.01) for k in range(int(seconds * 100) + 1)]


def test_sonar_reading_is_placed_at_the_interpolated_pose(tmp_path: Path) -> None:
    # robot (0, 0, 0) at 0 s and (1, 0, pi/2) at 1 s; a reading at 0.5 s sees the robot at
    # (0.5, 0, pi/4) and the sonar 0.1 m ahead of it at (0.570711, 0.070711), looking at pi/4
    rec = write_recording(tmp_path / "r.mcap",
                          [pose(T0, 0, 0, 0), pose(T0 + S, 1.0, 0, math.pi / 2)],
                          [sonar(T0 + S // 2, 1.0)])
    result = build_maps(rec, BuildConfig(extent=EXTENT, snapshot="end"))
    oracle = LogOddsGrid(GridFrame(-1.0, -1.0, 0.05, 80, 80))
    oracle.update_cone(0.570711, 0.070711, math.pi / 4, 1.0,
                       ConeModel(BETA, SONAR_MAX, 0.1, region_two="floor"))  # the defaults
    grid = result.grids["sonar"]
    assert grid.known.sum() > 100
    np.testing.assert_array_equal(grid.known, oracle.known())
    np.testing.assert_allclose(grid.prob, oracle.probability(), atol=1e-5)
    assert result.report.counts["sonar"]["echo"] == 1
    assert result.report.steps == 1


def test_every_refused_reading_is_counted_by_reason(tmp_path: Path) -> None:
    # poses every 100 ms over 0..1 s, with a 400 ms gap from 0.5 to 0.9 s (> 2 x 100 ms)
    stamps = [0, 1, 2, 3, 4, 5, 9, 10]
    poses = [pose(T0 + k * S // 10, 0.1 * k, 0, 0) for k in stamps]
    readings = [
        sonar(T0 - S // 20, 1.0),                   # before the track
        sonar(T0 + S // 10, 1.0),                   # echo
        sonar(T0 + 2 * S // 10, math.nan),          # invalid
        sonar(T0 + 25 * S // 100, 1.0, "sonar_x"),  # no mount for this frame
        sonar(T0 + 3 * S // 10, 0.05),              # below min range
        sonar(T0 + 4 * S // 10, 7.0),               # beyond max range: no echo, clears
        sonar(T0 + 5 * S // 10, 1.0),               # exactly at the pose before the gap: echo
        sonar(T0 + 7 * S // 10, 1.0),               # inside the gap
        sonar(T0 + 105 * S // 100, 1.0),            # after the track
    ]
    rec = write_recording(tmp_path / "r.mcap", poses, readings)
    build = iter_build(rec, BuildConfig(extent=EXTENT, snapshot="end"))
    snapshots = list(build)
    assert build.report.counts["sonar"] == {
        "echo": 2, "no_echo": 1, "invalid": 1, "too_close": 1, "before_pose_track": 1,
        "after_pose_track": 1, "in_pose_gap": 1, "unknown_frame": 1}
    assert [s.step for s in snapshots] == [3]
    assert build.report.pose_gaps == 1
    assert any("sonar_x" in note for note in build.report.notes)
    assert set(snapshots[0].grids) == {"sonar", "df_sonar", "conventional", "fused"}
    assert set(build.report.skipped) == {"laser", "df_laser"}


def test_laser_scan_is_deskewed_by_the_turn_during_its_sweep(tmp_path: Path) -> None:
    # turning at 1 rad/s; a scan at 0.5 s with 1 ms between beams sweeps 8 ms: mapped from the
    # pose at 0.504 s, its beams turned by 8 mrad * (i / 8 - 1/2)
    ranges = [1.0, math.nan, 2.0, math.inf, 1.5, 0.01, 1.2, 1.0, 5.6]
    rec = write_recording(tmp_path / "r.mcap", turning_poses(),
                          [scan(T0 + S // 2, ranges, time_increment=0.001)])
    # the message carries angle_min and angle_increment as float32
    increment = float(np.float32(LASER_INCREMENT))
    # the defaults: Region I half a cell's diagonal, no returns ignored, the optic-axis cells
    model = LaserModel.for_scan(increment, 5.6, 0.05 * math.sqrt(0.5), no_return_reach=0.0,
                                axis_halfwidth=0.025)
    base = float(np.float32(-4 * LASER_INCREMENT)) + np.arange(9) * increment
    sent = np.array(ranges, np.float32).astype(np.float64)
    sent[5] = np.nan  # too close: refused, must touch nothing
    sent[8] = np.inf  # float32(5.6) < 5.6, yet the maximum range: a no-echo beam
    for deskew, turn in ((True, 0.008), (False, 0.0)):
        result = build_maps(rec, BuildConfig(extent=EXTENT, snapshot="end",
                                             laser_deskew=deskew))
        oracle = LogOddsGrid(GridFrame(-1.0, -1.0, 0.05, 80, 80))
        yaw = 0.504
        oracle.update_scan(0.1 * math.cos(yaw), 0.1 * math.sin(yaw), yaw,
                           base + turn * (np.arange(9) / 8 - 0.5), sent, model)
        np.testing.assert_array_equal(result.grids["laser"].known, oracle.known())
        np.testing.assert_allclose(result.grids["laser"].prob, oracle.probability(), atol=1e-9)
    counts = result.report.counts
    assert counts["laser_scans"] == {"mapped": 1, "before_pose_track": 0, "after_pose_track": 0,
                                     "in_pose_gap": 0, "unknown_frame": 0}
    assert {k: v for k, v in counts["laser_beams"].items() if v} == {
        "echo": 5, "no_echo": 2, "invalid": 1, "too_close": 1}


def test_scan_overrunning_the_track_is_refused_with_all_its_beams(tmp_path: Path) -> None:
    # the 8 x 5 ms sweep of a scan 2 ms before the last pose ends 38 ms after it
    rec = write_recording(tmp_path / "r.mcap", turning_poses(),
                          [scan(T0 + S // 2, [1.0] * 9),
                           scan(T0 + S - 2 * 10**6, [1.0] * 9, time_increment=0.005)])
    report = build_maps(rec, BuildConfig(extent=EXTENT, snapshot="end")).report
    assert report.counts["laser_scans"]["mapped"] == 1
    assert report.counts["laser_scans"]["after_pose_track"] == 1
    assert report.counts["laser_beams"]["after_pose_track"] == 9
    assert set(report.skipped) == {"sonar", "df_sonar"}


def station_recording(path: Path) -> Path:
    """Poses over 0..10 s, a sonar reading every 0.5 s from 0.25 s, stations ending at 3, 6
    and 12 s (the last after the last reading, at 9.75 s)."""
    poses = [pose(T0 + k * S // 10, 0.01 * k, 0, 0) for k in range(101)]
    readings = [sonar(T0 + S // 4 + k * S // 2, 1.0) for k in range(20)]
    stations = [(T0 + 2 * S, "begin 0"), (T0 + 3 * S, "end 0"), (T0 + 5 * S, "begin 1"),
                (T0 + 6 * S, "end 1"), (T0 + 11 * S, "begin 2"), (T0 + 12 * S, "end 2")]
    return write_recording(path, poses, readings, stations)


@pytest.mark.parametrize(("snapshot", "expected"), [
    ("station", [(6, 3.0), (12, 6.0), (20, 12.0)]),
    ("end", [(20, 9.75)]),
    (2.0, [(4, 2.0), (8, 4.0), (12, 6.0), (16, 8.0), (20, 9.75)]),
    ("reading", [(k + 1, 0.25 + 0.5 * k) for k in range(20)]),
])
def test_snapshot_schedules(tmp_path: Path, snapshot: str | float,
                            expected: list[tuple[int, float]]) -> None:
    rec = station_recording(tmp_path / "r.mcap")
    snapshots = list(iter_build(rec, BuildConfig(extent=EXTENT, snapshot=snapshot)))
    assert [(s.step, (s.stamp_ns - T0) / S) for s in snapshots] == expected
    assert [s.index for s in snapshots] == list(range(len(expected)))


def test_snapshots_are_independent_of_later_readings(tmp_path: Path) -> None:
    rec = station_recording(tmp_path / "r.mcap")
    first, *_, last = iter_build(rec, BuildConfig(extent=EXTENT, snapshot="station"))
    alone = build_maps(rec, BuildConfig(extent=EXTENT, snapshot="end")).grids["sonar"]
    np.testing.assert_array_equal(last.grids["sonar"].prob, alone.prob)
    assert first.grids["sonar"].known.sum() < last.grids["sonar"].known.sum()


@pytest.mark.parametrize(("config", "message"), [
    (BuildConfig(filter_preset="nope"), "filter preset 'nope'"),
    (BuildConfig(fusion="mean"), "fusion 'mean'"),
    (BuildConfig(snapshot="weekly"), "snapshot 'weekly'"),
    (BuildConfig(snapshot=-1.0), "snapshot period"),
    (BuildConfig(resolution=0.0), "resolution"),
    (BuildConfig(extent=(0.0, 0.0, -1.0, 1.0)), "extent"),
    (BuildConfig(clamp=(0.6, 0.9)), "clamp"),
    (BuildConfig(laser_group=0), "laser_group"),
    (BuildConfig(extent=(0.0, 0.0, 1e5, 1e5)), "GiB"),
])
def test_bad_configurations_are_refused_before_any_work(tmp_path: Path, config: BuildConfig,
                                                        message: str) -> None:
    rec = station_recording(tmp_path / "r.mcap")
    calls = []
    with pytest.raises(DflogError, match=message):
        iter_build(rec, config, progress=lambda done, total: calls.append(done))
    assert calls == []


def test_conventional_thresholds_out_of_order_are_refused() -> None:
    with pytest.raises(ConfigError, match="t_free"):
        BuildConfig(conventional=ConventionalParams(t_occ=0.3, t_free=0.6))


def test_recordings_that_cannot_be_mapped(tmp_path: Path) -> None:
    no_poses = write_recording(tmp_path / "a.mcap", [], [sonar(T0, 1.0)])
    with pytest.raises(RecordingError, match="no poses on /pose"):
        iter_build(no_poses)
    no_ranges = write_recording(tmp_path / "b.mcap", [pose(T0, 0, 0, 0), pose(T0 + S, 0, 0, 0)])
    with pytest.raises(RecordingError, match="no range channel"):
        iter_build(no_ranges)


def test_grid_frame_without_blueprint_covers_the_track_and_what_the_readings_map(
        tmp_path: Path) -> None:
    rec = write_recording(tmp_path / "r.mcap", [pose(T0, 0, 0, 0), pose(T0 + S, 1.0, 0, 0)],
                          [sonar(T0, 1.0), sonar(T0 + S // 2, 7.0)])
    frame = iter_build(rec).frame
    # the sonar 0.1 m ahead reads 1 m: its disc of 1 + 0.1 (tolerance) around (0.1, 0) spans
    # x -1.0..1.2, y -1.1..1.1; the no echo at 0.5 s is ignored; the track x 0..1; 2 cells
    # (0.1 m) to spare: x -1.1..1.3, y -1.2..1.2
    assert (frame.origin_x, frame.origin_y) == pytest.approx((-1.1, -1.2))
    assert (frame.width, frame.height) == (48, 48)
    # clearing the no echo up to R = 6.4516 from (0.6, 0) widens it to x 7.0516
    frame = iter_build(rec, BuildConfig(sonar_no_echo="clear:R")).frame
    assert frame.origin_x + frame.width * 0.05 == pytest.approx(7.2, abs=0.05)


def test_grid_frame_is_the_blueprint_frame_at_the_build_resolution(tmp_path: Path) -> None:
    blueprint = load_blueprint(resolve_environment("env1"))
    x, y, theta = blueprint.start_pose()
    rec = write_recording(tmp_path / "r.mcap", [pose(T0, x, y, theta), pose(T0 + S, x, y, theta)],
                          [sonar(T0, 1.0)], blueprint=blueprint)
    assert iter_build(rec, BuildConfig(resolution=0.1)).frame == blueprint.frame.at_resolution(0.1)


def test_dflog_build_writes_every_output_deterministically(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture) -> None:
    blueprint = load_blueprint(resolve_environment("env1"))
    x, y, _ = blueprint.start_pose()
    poses = [pose(T0 + k * 10**7, x, y, 0.02 * k) for k in range(101)]
    readings = [sonar(T0 + k * 10**8, 1.5) for k in range(10)]
    readings += [scan(T0 + k * 5 * 10**7, [1.0, 1.2, 1.4, math.nan, 2.0, 2.2, 2.4, 2.6, 5.9])
                 for k in range(19)]
    rec = write_recording(tmp_path / "r.mcap", poses, readings,
                          [(T0 + 4 * 10**8, "end 0")], blueprint=blueprint)
    source_bytes = rec.read_bytes()
    outputs = []
    for name in ("a", "b"):
        assert main(["build", str(rec), "--out", str(tmp_path / name), "--resolution", "0.1"]) == 0
        outputs.append({p.name: p.read_bytes() for p in sorted((tmp_path / name).iterdir())})
    assert outputs[0] == outputs[1]
    assert rec.read_bytes() == source_bytes
    grids = ("sonar", "laser", "conventional", "df_sonar", "df_laser", "fused")
    expected = {f"{g}{ext}" for g in grids
                for ext in (".yaml", ".pgm", ".prob.npy", ".known.npy", ".npz")}
    assert set(outputs[0]) == expected | {"grids.mcap", "summary.json"}

    out = tmp_path / "a"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["snapshots_written"] == 2  # the station's end, and the end
    assert summary["report"]["counts"]["laser_beams"]["invalid"] == 19
    assert summary["report"]["counts"]["laser_beams"]["no_echo"] == 19
    printed = capsys.readouterr().out
    for grid in grids:
        assert summary["grids"][grid]["match"] is not None
        assert f"{summary['grids'][grid]['match']:.4f}" in printed
    # both baselines, side by side; conventional is the default one, common-threshold
    baselines = summary["baseline_match"]
    assert set(baselines) == {"common_threshold", "laser_confirmed"}
    assert baselines["common_threshold"] == summary["grids"]["conventional"]["match"]
    assert f"laser_confirmed {baselines['laser_confirmed']:.4f}" in printed

    derived = open_recording(out / "grids.mcap")
    assert {t for t in derived.channels if t.startswith("/grid/")} == {f"/grid/{g}"
                                                                       for g in grids}
    assert derived.channels["/grid/fused"].message_count == 2
    *_, (_, _, last) = derived.messages(["/grid/fused"])
    prob = np.load(out / "fused.prob.npy")
    known = np.load(out / "fused.known.npy")
    expected_data = np.where(known, np.rint(prob.astype(np.float64) * 100), -1).astype(np.int8)
    np.testing.assert_array_equal(np.asarray(last.data).reshape(prob.shape), expected_data)
    assert (last.width, last.resolution) == (prob.shape[1], pytest.approx(0.1))  # float32
    trinary = load_map_server(out / "fused.yaml")
    assert trinary.data.shape == prob.shape
    # map_server reads back dflog's decision: known and above 0.5 occupied, below 0.5 free
    np.testing.assert_array_equal(trinary.data == 100, known & (prob > 0.5))
    np.testing.assert_array_equal(trinary.data == 0, known & (prob < 0.5))


def test_a_simulated_station_session_end_to_end(tmp_path: Path) -> None:
    from recorders.sim.session import simulate

    summary = simulate("env1", tmp_path / "sim.mcap", seed=3, stations=True)
    build = iter_build(tmp_path / "sim.mcap", BuildConfig(resolution=0.1))
    snapshots = list(build)
    rec = open_recording(tmp_path / "sim.mcap")
    counts = build.report.counts
    sonar_messages = sum(n for topic, n in summary.messages.items() if topic.startswith("/sonar"))
    assert sum(counts["sonar"].values()) == sonar_messages
    assert sum(counts["laser_scans"].values()) == summary.messages["/scan"]
    assert sum(counts["laser_beams"].values()) == summary.messages["/scan"] * 682
    assert len(snapshots) == summary.stations
    assert snapshots[-1].step == build.report.steps
    assert build.frame == rec.blueprint.frame.at_resolution(0.1)
    assert set(snapshots[-1].grids) == {"sonar", "laser", "conventional", "df_sonar",
                                        "df_laser", "fused"}


def test_the_python_api_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture) -> None:
    doc = (Path(__file__).resolve().parents[1] / "docs" / "python-api.md").read_text()
    session = doc.split("## A longer session", 1)[1]  # the five lines: tests/test_python_api.py
    example = session.split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    exec(compile(example, "docs/python-api.md", "exec"), {})
    assert "MATCH" in capsys.readouterr().out
    assert json.loads((tmp_path / "maps" / "summary.json").read_text())["config"]["fusion"] == "max"


def test_dflog_build_reports_bad_input_in_one_line(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture) -> None:
    assert main(["build", str(tmp_path / "missing.mcap"), "--out", str(tmp_path / "o")]) == (
        RecordingError.exit_code)
    error = capsys.readouterr().err
    assert error.startswith("dflog build: error:") and "missing.mcap" in error
    assert error.count("\n") == 1 and error.endswith("\n")
    rec = station_recording(tmp_path / "r.mcap")
    assert main(["build", str(rec), "--out", str(tmp_path / "o"), "--filter-preset", "nope"]) == (
        ConfigError.exit_code)
    error = capsys.readouterr().err
    assert error.startswith("dflog build: error: filter preset 'nope'") and error.count("\n") == 1
    assert not (tmp_path / "o").exists()  # refused before anything is written
    with pytest.raises(SystemExit):
        main(["build", str(rec), "--out", str(tmp_path / "o"), "--snapshot", "weekly"])
    assert "expected station, end, reading or a period" in capsys.readouterr().err


def test_the_source_recording_is_never_overwritten(tmp_path: Path) -> None:
    rec = station_recording(tmp_path / "grids.mcap")
    before = rec.read_bytes()
    with pytest.raises(DflogError, match="source is never overwritten"):
        build_maps(rec, BuildConfig(extent=EXTENT), out_dir=tmp_path)
    assert rec.read_bytes() == before


def test_without_a_rig_mounts_come_from_tf_static_and_cones_from_the_readings(
        tmp_path: Path) -> None:
    from dflog.recording.messages import TFMessage, TransformStamped

    path = write_recording(tmp_path / "r.mcap",
                           [pose(T0, 0, 0, 0), pose(T0 + S, 1.0, 0, math.pi / 2)],
                           [sonar(T0 + S // 2, 1.0)], rig=None)
    with_tf = tmp_path / "tf.mcap"
    rec = open_recording(path)
    with RecordingWriter(with_tf, session={"environment": "test"}) as writer:
        writer.write("/tf_static", TFMessage([TransformStamped(T0, "base_link", "sonar_s1", 0.1)]),
                     T0)
        for topic, log_time, message in rec.messages():
            writer.write(topic, message, log_time)
    result = build_maps(with_tf, BuildConfig(extent=EXTENT, snapshot="end"))
    # the cone as the message carries it: field_of_view and max_range are float32
    beta = float(np.float32(2 * BETA)) / 2
    oracle = LogOddsGrid(GridFrame(-1.0, -1.0, 0.05, 80, 80))
    oracle.update_cone(0.570711, 0.070711, math.pi / 4, 1.0,
                       ConeModel(beta, float(np.float32(SONAR_MAX)), 0.1, region_two="floor"))
    np.testing.assert_array_equal(result.grids["sonar"].known, oracle.known())
    np.testing.assert_allclose(result.grids["sonar"].prob, oracle.probability(), atol=1e-5)
    # without /tf_static nothing mounts the sonar: counted, noted, not mapped
    report = build_maps(path, BuildConfig(extent=EXTENT, snapshot="end")).report
    assert report.counts["sonar"]["unknown_frame"] == 1
    assert any("sonar_s1" in note for note in report.notes)


def test_a_bad_scan_part_way_names_itself_and_leaves_no_output(tmp_path: Path) -> None:
    # a good scan, a station's end (a snapshot is written), then a scan with no beam spacing
    bad = scan(T0 + 6 * S // 10, [1.0] * 9)
    bad = LaserScan(bad.stamp_ns, "laser", bad.angle_min, bad.angle_max, 0.0,
                    bad.time_increment, bad.scan_time, bad.range_min, bad.range_max, bad.ranges)
    rec = write_recording(tmp_path / "r.mcap", turning_poses(),
                          [scan(T0 + 2 * S // 10, [1.0] * 9), bad],
                          stations=[(T0 + 4 * S // 10, "end 0")])
    good = write_recording(tmp_path / "good.mcap", turning_poses(),
                           [scan(T0 + 2 * S // 10, [1.0] * 9)],
                           stations=[(T0 + 4 * S // 10, "end 0")])
    earlier = tmp_path / "earlier"
    build_maps(good, BuildConfig(extent=EXTENT), out_dir=earlier)
    before = {p.name: p.read_bytes() for p in earlier.iterdir()}
    message = (r"r\.mcap: laser scans of frame 'laser' from stamp 1700000000600000000 ns: "
               r"angle_min -0\.0245\d+, angle_increment 0\.0 rad: expected finite angles and a "
               r"non-zero beam spacing")
    for out in (tmp_path / "new", earlier):
        with pytest.raises(RecordingError, match=message):
            build_maps(rec, BuildConfig(extent=EXTENT), out_dir=out, force=True)
    assert not (tmp_path / "new").exists()
    assert {p.name: p.read_bytes() for p in earlier.iterdir()} == before  # as it was
    assert sorted(p.name for p in tmp_path.iterdir()) == ["earlier", "good.mcap", "r.mcap"]
    mine = tmp_path / "kept"  # a folder with other files: the build would replace it whole
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    with pytest.raises(DflogError, match=r"kept: holds files a build does not write "
                                         r"\(notes\.txt\); a build replaces its whole folder"):
        build_maps(good, BuildConfig(extent=EXTENT), out_dir=mine, force=True)
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    with pytest.raises(DflogError, match=r"earlier: the output exists; pass --force"):
        build_maps(good, BuildConfig(extent=EXTENT), out_dir=earlier)
    build_maps(good, BuildConfig(extent=EXTENT, resolution=0.1), out_dir=earlier, force=True)
    assert {p.name: p.read_bytes() for p in earlier.iterdir()} != before  # replaced whole
    assert set(before) == {p.name for p in earlier.iterdir()}


def test_an_extent_off_the_blueprint_is_refused_before_writing(tmp_path: Path) -> None:
    blueprint = load_blueprint(resolve_environment("env1"))
    x, y, theta = blueprint.start_pose()
    rec = write_recording(tmp_path / "r.mcap", [pose(T0, x, y, theta), pose(T0 + S, x, y, theta)],
                          [sonar(T0, 1.0)], blueprint=blueprint)
    with pytest.raises(DflogError, match=r"blueprint \(.*\) and grid \(.*\) do not overlap"):
        build_maps(rec, BuildConfig(extent=(100.0, 100.0, 101.0, 101.0)), out_dir=tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_scans_read_for_the_extent_are_mapped_as_if_read_again(monkeypatch, tmp_path) -> None:
    from analysis.rebuild import plan as plan_module
    from recorders.importers.carmen import import_carmen

    log = Path(__file__).resolve().parents[1] / "recordings" / "carmen" / "orebro-corrected.log.gz"
    orebro = tmp_path / "orebro.mcap"  # no blueprint: the extent comes from the scans
    import_carmen(log, orebro)
    kept = plan_module.plan_build(orebro)
    assert kept.laser_scans is not None
    assert sum(len(scans) for scans in kept.laser_scans) == \
        open_recording(orebro).channels["/scan"].message_count
    monkeypatch.setattr(plan_module, "KEPT_SCAN_BYTES", 0)  # too long to keep: read again
    again = plan_module.plan_build(orebro)
    assert again.laser_scans is None
    *_, from_kept = iter_build(kept)
    *_, from_file = iter_build(again)
    for name, grid in from_kept.grids.items():
        assert np.array_equal(grid.prob, from_file.grids[name].prob), name


def test_grids_are_written_in_the_frame_of_the_poses_they_were_built_from(
        tmp_path: Path) -> None:
    # raw odometry in "odom": the grids say "odom" too, so they chain with the recording's /tf
    poses = [PoseStamped.planar(T0 + k * S // 10, "odom", 0.1 * k, 0.0, 0.0) for k in range(11)]
    rec = write_recording(tmp_path / "odom.mcap", poses, [sonar(T0 + S // 2, 1.0)])
    out = tmp_path / "maps"
    build_maps(rec, BuildConfig(extent=EXTENT, snapshot="end"), out_dir=out)
    grids = open_recording(out / "grids.mcap")
    frames = {topic: grids.frame_ids(topic) for topic in grids.channels
              if topic.startswith("/grid/")}
    assert frames and all(found == {"odom"} for found in frames.values())


def test_the_cold_start_benchmark_alternates_fresh_builds_with_a_bare_numpy_import(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from dflog.app.bench import cold_start

    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")
    timed: list[tuple[list[str], dict[str, str]]] = []

    def fake_seconds(argv: list[str], env: dict[str, str]) -> float:
        timed.append((argv, env))
        if "build" not in argv:
            return 0.5  # every numpy import 0.5 s
        return 4.0 if env.get("DFLOG_KERNELS") == "jit" else 2.0  # every build 2 s, JIT 4 s

    monkeypatch.setattr(cold_start, "_seconds", fake_seconds)
    figures = cold_start.run(quick=False)
    from analysis.kernel_loader import KIND

    assert figures == {"build_small_room_wall_seconds": 2.0,
                       "build_small_room_numpy_import_seconds": 0.5,
                       "build_small_room_ratio_vs_python_startup": 4.0,
                       "build_small_room_wall_seconds_jit": 4.0,
                       "kernels_ahead_of_time": float(KIND == "aot")}
    numpy = [sys.executable, "-c", "import numpy"]
    kinds = [("jit" if env.get("DFLOG_KERNELS") == "jit" else "build")
             if argv[:4] == [sys.executable, "-m", "dflog.app.cli", "build"]
             else "numpy" if argv == numpy else "?" for argv, env in timed]
    # an untimed warm-up of each, then five of each in turn, each build into a new folder
    assert kinds == ["build", "jit", "numpy"] + ["numpy", "build", "jit"] * 5
    builds = [argv for argv, _ in timed if argv != numpy]
    assert all(argv[4] == str(cold_start.SMALL_ROOM) for argv in builds)
    assert len({argv[-1] for argv in builds}) == 12
    # bytecode cached as for a user, whatever the benchmark's own environment says
    assert all("PYTHONDONTWRITEBYTECODE" not in env and env["PYTHONPYCACHEPREFIX"]
               for _, env in timed)
