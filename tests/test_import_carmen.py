"""CARMEN importer: line formats, geometry, poses, times, the rig, and the two shipped logs."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy import ndimage

from dflog.errors import DflogError
from dflog.recording.reader import open_recording
from dflog.recording.writer import IMPORTED_CHUNK_SPAN_NS
from dflog.world.rig import load_rig
from recorders.importers.carmen import (
    SYNTHETIC_STEP_NS,
    import_carmen,
    laser_geometry,
    monotonic_times,
    parse_carmen,
    relative_pose,
    remove_mount,
)

REPO = Path(__file__).resolve().parents[1]
CARMEN = REPO / "recordings" / "carmen"  # the six logs ship with the project


def write_log(tmp_path: Path, text: str, name: str = "test.log") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def imported(tmp_path: Path, text: str, **kwargs) -> tuple:
    log = write_log(tmp_path, text)
    summary = import_carmen(log, tmp_path / "out.mcap", **kwargs)
    return summary, open_recording(tmp_path / "out.mcap")


# A robot driving along +x at 0.5 m/s, odometry at 9, 10, 11 s and a 4-beam FLASER at 10 s.
RAW_LOG = """\
# message formats defined: PARAM ODOM FLASER
PARAM robot_frontlaser_offset 0.0 nohost 0
ODOM 0.0 0.0 0.0 0.5 0 0 9.0 host 9.0
FLASER 4 1.0 2.0 50.0 0.0 0.5 0.0 0.0 0.5 0.0 0.0 10.0 host 10.0
ODOM 0.5 0.0 0.0 0.5 0 0 10.0 host 10.0
ODOM 1.0 0.0 0.0 0.5 0 0 11.0 host 11.0
"""

# The same, corrected: the FLASER pose is 0.1 m off the odometry and echoed by an ODOM line.
CORRECTED_LOG = """\
ODOM 0.0 0.0 0.0 0.5 0 0 9.0 host 9.0
FLASER 4 1.0 2.0 50.0 0.0 0.5 0.1 0.0 0.5 0.1 0.0 10.0 host 10.0
ODOM 0.5 0.1 0.0 0 0 0 0 pippo 0
NEFF 15
ODOM 1.0 0.1 0.0 0.5 0 0 11.0 host 11.0
"""


# ---------------------------------------------------------------------------------------------
# Geometry and pose algebra


def test_flaser_angles_follow_the_beam_count_convention() -> None:
    even = laser_geometry({}, "front", 180)  # -90 .. +89 deg, pi/n apart
    assert even.angle_min == pytest.approx(-math.pi / 2)
    assert even.angle_increment == pytest.approx(math.pi / 180)
    odd = laser_geometry({}, "front", 181)  # -90 .. +90 deg, pi/(n-1) apart
    assert odd.angle_min + 180 * odd.angle_increment == pytest.approx(math.pi / 2)
    fine = laser_geometry({}, "front", 361)
    assert fine.angle_increment == pytest.approx(math.pi / 360)
    assert even.max_range == 50.0


def test_param_values_override_the_laser_geometry() -> None:
    params = {"laser_front_laser_fov": "100", "laser_front_laser_resolution": "0.5",
              "robot_front_laser_max": "30.0"}
    geometry = laser_geometry(params, "front", 201)
    assert geometry.angle_min == pytest.approx(math.radians(-50))
    assert geometry.angle_increment == pytest.approx(math.radians(0.5))
    assert geometry.max_range == 30.0


def test_mount_removal_inverts_the_relative_pose() -> None:
    # A laser 0.2 m ahead of a robot heading +y (90 deg) at (1, 2) sits at (1, 2.2).
    assert remove_mount((1.0, 2.2, math.pi / 2), (0.2, 0.0, 0.0)) == pytest.approx(
        (1.0, 2.0, math.pi / 2))
    assert relative_pose((1.0, 2.0, math.pi / 2), (1.0, 2.2, math.pi / 2)) == pytest.approx(
        (0.2, 0.0, 0.0))


# ---------------------------------------------------------------------------------------------
# Times


def test_monotonic_times_keep_good_timestamps() -> None:
    times, note = monotonic_times(np.array([1.0, 2.0, 2.0, 3.5]))
    assert times.tolist() == [1_000_000_000, 2_000_000_000, 2_000_000_000, 3_500_000_000]
    assert note is None


def test_monotonic_times_order_missing_and_backward_stamps_by_line() -> None:
    times, note = monotonic_times(np.array([1.0, 0.0, 2.0, 1.5, 3.0]))
    step = SYNTHETIC_STEP_NS
    assert times.tolist() == [1_000_000_000, 1_000_000_000 + step, 2_000_000_000,
                              2_000_000_000 + step, 3_000_000_000]
    assert "1 missing" in note and "1 going backwards (by up to 0.500 s)" in note


def test_monotonic_times_continue_after_a_clock_restart() -> None:
    times, note = monotonic_times(np.array([100.0, 101.0, 5.0, 6.0]))
    restart = 101_000_000_000 + SYNTHETIC_STEP_NS
    assert times.tolist() == [100_000_000_000, 101_000_000_000, restart,
                              restart + 1_000_000_000]
    assert "1 clock restarts" in note


# ---------------------------------------------------------------------------------------------
# Parsing and poses


def test_malformed_lines_are_reported_with_their_number_and_skipped() -> None:
    log = parse_carmen([
        "FLASER 3 1.0 2.0 3.0\n",                   # ranges but no pose
        "ODOM 1 2 x 0 0 0 5.0 host 5.0\n",          # not a number
        "ODOM 1 2 0.5 0 0 0 5.0 host 5.0\n",
        "RAWLASER1 0 -1.57 3.14 0.01 8 0.01 0 0 0 5.0 host 5.0\n",
    ], "t.log")
    assert [line.pose for line in log.odometry] == [(1.0, 2.0, 0.5)]
    assert log.summary.skipped["malformed FLASER lines"] == 1
    assert log.summary.skipped["malformed ODOM lines"] == 1
    assert log.summary.skipped["unsupported RAWLASER1 lines"] == 1
    assert log.summary.problems[0].startswith("t.log:1: FLASER: laser pose:")
    assert log.summary.problems[1].startswith("t.log:2: ODOM: pose:")
    assert "could not convert string to float: 'x'" in log.summary.problems[1]


def test_the_report_lists_twenty_problems_and_counts_the_rest() -> None:
    log = parse_carmen(["ODOM 1 2\n"] * 25 + ["ODOM 1 2 0.5 0 0 0 5.0 host 5.0\n"], "t.log")
    lines = log.summary.report().splitlines()
    assert lines[:4] == ["imported t.log", "read: 1 ODOM", "written: nothing",
                         "repaired: nothing"]
    assert lines[4] == "skipped: 25 malformed ODOM lines"
    assert lines[5] == ("  t.log:1: ODOM: pose: expected 3 values from field 1, "
                        "the line has 2 fields")
    assert lines[24].startswith("  t.log:20: ODOM:")
    assert lines[25:] == ["  ... and 5 more"]


def test_raw_log_maps_with_odometry(tmp_path: Path) -> None:
    summary, rec = imported(tmp_path, RAW_LOG)
    poses = rec.poses()
    assert poses["x"].to_list() == [0.0, 0.5, 1.0]
    assert set(poses["frame_id"].to_list()) == {"odom"}
    assert poses["stamp_ns"].to_list() == [9_000_000_000, 10_000_000_000, 11_000_000_000]
    assert rec.session["poses"] == "ODOM lines (raw odometry)"
    assert any(note.startswith("poses: raw odometry") for note in summary.notes)
    scans = rec.scans()
    assert scans.stamp_ns.tolist() == [10_000_000_000]
    assert scans.angles() == pytest.approx([-math.pi / 2, -math.pi / 4, 0.0, math.pi / 4])
    # 50 m is the maximum: no return (+inf); 0.0 is no reading at all (NaN).
    assert scans.ranges[0, :2].tolist() == [1.0, 2.0]
    assert scans.ranges[0, 2] == np.inf and np.isnan(scans.ranges[0, 3])


def test_corrected_log_maps_with_the_laser_poses(tmp_path: Path) -> None:
    summary, rec = imported(tmp_path, CORRECTED_LOG)
    poses = rec.poses()
    assert poses.select("stamp_ns", "x", "y", "frame_id").rows() == [
        (10_000_000_000, 0.5, 0.1, "map")]
    assert summary.skipped["ODOM echo lines (repeat the laser line's pose)"] == 1
    assert summary.skipped["raw ODOM lines (the laser lines hold the corrected poses)"] == 2
    assert summary.skipped["gmapping particle counts (NEFF)"] == 1
    assert summary.read == {"ODOM": 3, "FLASER": 1}
    assert rec.session["poses"] == "laser lines (corrected)"


@pytest.mark.parametrize(("log", "frame"), [(RAW_LOG, "odom"), (CORRECTED_LOG, "map")])
def test_whichever_poses_drive_pose_drive_tf(tmp_path: Path, log: str, frame: str) -> None:
    # raw odometry: the ODOM lines in odom; a corrected log: the laser lines' poses in map
    summary, rec = imported(tmp_path, log)
    poses = rec.poses()
    tfs = [(log_ns, tf.transforms) for _, log_ns, tf in rec.messages(["/tf"])]
    assert summary.written["/tf"] == len(tfs) == len(poses)
    assert [log_ns for log_ns, _ in tfs] == poses["log_time_ns"].to_list()
    assert [(t.frame_id, t.child_frame_id, t.stamp_ns, t.x, t.y) for _, (t,) in tfs] == [
        (frame, "base_link", *row) for row in poses.select("stamp_ns", "x", "y").rows()]


def test_laser_poses_off_the_odometry_count_as_corrected_without_echo_lines(
        tmp_path: Path) -> None:
    log = CORRECTED_LOG.replace("ODOM 0.5 0.1 0.0 0 0 0 0 pippo 0\n", "")
    summary, rec = imported(tmp_path, log)
    assert rec.poses()["y"].to_list() == [0.1]
    note = next(note for note in summary.notes if note.startswith("poses:"))
    # Odometry at 10 s, halfway between (0, 0) and the re-anchored (1, 0.1): (0.5, 0.05).
    assert "0 ODOM lines echo" in note and "5.0 cm from the raw odometry" in note


def test_front_laser_offset_goes_into_the_rig_and_out_of_the_pose(tmp_path: Path) -> None:
    # Robot at (1, 2) heading +y, laser 0.2 m ahead: the FLASER line holds the laser's pose.
    _, rec = imported(tmp_path, (
        "PARAM robot_frontlaser_offset 0.2 nohost 0\n"
        f"FLASER 2 1.0 1.0 1.0 2.2 {math.pi / 2} 1.0 2.2 {math.pi / 2} 4.0 host 4.0\n"))
    assert rec.rig.laser.mount.x == 0.2
    assert rec.poses().select("x", "y").rows()[0] == pytest.approx((1.0, 2.0))
    (transform,) = rec.transforms()
    assert (transform.frame_id, transform.child_frame_id, transform.x) == (
        "base_link", "laser", 0.2)


def test_robotlaser_lines_bring_geometry_and_mount(tmp_path: Path) -> None:
    # 3 beams from -0.5 rad, 0.5 rad apart, max 8 m; laser 0.1 m ahead and turned by 0.2 rad of a
    # robot at (2, 3) heading 0; one remission value.
    line = ("ROBOTLASER1 0 -0.5 1.0 0.5 8.0 0.01 0 3 1.5 8.0 2.5 1 0.3 "
            "2.1 3.0 0.2 2.0 3.0 0.0 0 0 0 0 0 7.0 host 7.0\n")
    summary, rec = imported(tmp_path, "FLASER 2 1 1 0 0 0 0 0 0 7.0 host 7.0\n" + line)
    scans = rec.scans()
    assert scans.angles() == pytest.approx([-0.5, 0.0, 0.5])
    assert scans.ranges[0].tolist() == [1.5, np.inf, 2.5]
    laser = rec.rig.laser
    assert (laser.mount.x, laser.mount.y, laser.mount.yaw) == pytest.approx((0.1, 0.0, 0.2))
    assert laser.max_range == 8.0
    assert rec.poses().select("x", "y", "theta").rows() == [(2.0, 3.0, 0.0)]
    assert summary.skipped["FLASER lines (the log's ROBOTLASER1 lines hold the scans)"] == 1
    assert rec.session["poses"] == "laser lines"  # no ODOM line: not "odometry"


def test_a_field_of_view_in_radians_is_read_as_radians(tmp_path: Path) -> None:
    # PARAM laser_front_laser_fov 3.14159 is pi radians, not a 3-degree laser.
    summary, rec = imported(tmp_path, (
        "PARAM laser_front_laser_fov 3.14159 nohost 0\n"
        "FLASER 4 1.0 1.0 1.0 1.0 0 0 0 0 0 0 1.0 host 1.0\n"))
    assert rec.scans().angles() == pytest.approx([-math.pi / 2, -math.pi / 4, 0.0, math.pi / 4],
                                                 abs=1e-5)
    assert summary.repaired == {"PARAM laser_front_laser_fov read as radians": 1}
    assert any("read as radians (180.0 degrees)" in note for note in summary.notes)
    # A resolution in radians beside it fits the beam count in radians; in degrees, degrees.
    params = {"laser_front_laser_fov": "3.14159", "laser_front_laser_resolution": "0.0174533"}
    assert laser_geometry(params, "front", 181).angle_increment == pytest.approx(math.pi / 180)
    params["laser_front_laser_resolution"] = "1.0"
    assert laser_geometry(params, "front", 181).angle_increment == pytest.approx(math.pi / 180)


def test_times_too_coarse_to_order_the_lines_follow_the_lines(tmp_path: Path) -> None:
    # 406 scans and two distinct stamps, as a log written with "%g" (1.13486e+09) has.
    lines = [f"FLASER 2 1.0 1.0 {0.01 * k} 0 0 {0.01 * k} 0 0 "
             f"{'1.13486e+09' if k < 300 else '1.13487e+09'} host 0\n" for k in range(406)]
    summary, rec = imported(tmp_path, "".join(lines))
    stamps = rec.scans().stamp_ns
    assert stamps[0] == 1_134_860_000 * 10**9
    assert np.all(np.diff(stamps) == SYNTHETIC_STEP_NS)
    assert np.array_equal(rec.poses()["stamp_ns"].to_numpy(), stamps)
    assert summary.repaired["line times synthesised in line order"] == 405  # all but the first
    assert any(note.startswith("timestamps too coarse to order the lines (2 distinct among "
                               "406 lines, e.g. 1.13486e+09)") for note in summary.notes)
    # 3 distinct stamps in 12 lines (25 %) still order them; 2 in 12 (17 %) do not.
    _, note = monotonic_times(np.array([1.0, 2.0, 3.0] * 4))
    assert note.startswith("timestamps: 9 going backwards")
    _, note = monotonic_times(np.array([1.0, 2.0] * 6))
    assert note.startswith("timestamps too coarse")


def test_plain_string_paths_and_the_counts_kept_in_the_recording(tmp_path: Path) -> None:
    log = write_log(tmp_path, CORRECTED_LOG.replace("11.0 host 11.0", "8.0 host 8.0"))
    summary = import_carmen(str(log), str(tmp_path / "out.mcap"))
    stored = open_recording(tmp_path / "out.mcap").metadata["dflog.import"]
    assert stored["source"] == str(log)
    assert stored["read.FLASER"] == "1" and stored["written./scan"] == "1"
    assert stored["repaired.line times synthesised in line order"] == "1"  # 8 s after 10 s
    assert stored["skipped.gmapping particle counts (NEFF)"] == "1"
    assert stored["notes"] == str(len(summary.notes))


SONAR_LOG = """\
ODOM 0.0 0.0 0.0 0 0 0 1.0 host 1.0
SONAR 0.5 2 1.25 3.0 0.1 0.05 0.3 0.1 -0.05 -0.3 1.5 host 1.5
SONAR 0.5 2 2.5 1.75 0.1 0.05 0.3 0.1 -0.05 -0.3 2.0 host 2.0
SONAR 0.5 1 2.5 0.1 0.05 0.3 2.2 host 2.2
TRUEPOS 0.1 0.2 0.3 0.0 0.0 0.0 2.5 host 2.5
ODOM 1.0 0.0 0.0 0 0 0 3.0 host 3.0
"""


def test_sonar_lines_make_the_ring_and_its_readings(tmp_path: Path) -> None:
    summary, rec = imported(tmp_path, SONAR_LOG)
    ring = rec.rig.sonars
    assert [s.name for s in ring] == ["s1", "s2"]
    assert (ring[0].mount.x, ring[0].mount.y, ring[0].mount.yaw) == pytest.approx(
        (0.1, 0.05, 0.3))
    assert ring[1].beta == pytest.approx(0.25)
    assert ring[0].max_range == 3.0  # the largest reading: the ring's no-echo value
    sonar = rec.sonar()
    readings = sonar.select("stamp_ns", "topic", "range_m").rows()
    assert readings == [(1_500_000_000, "/sonar/s1", 1.25), (1_500_000_000, "/sonar/s2", np.inf),
                        (2_000_000_000, "/sonar/s1", 2.5), (2_000_000_000, "/sonar/s2", 1.75)]
    assert sonar["field_of_view"].to_list() == pytest.approx([0.5] * 4)
    assert rec.poses("/pose/truth").select("x", "y").rows() == [(0.1, 0.2)]
    assert rec.rig.laser is None
    assert summary.written["/pose"] == 2
    (problem,) = summary.problems
    assert problem.endswith("test.log:4: SONAR: 1 sonars, the first line has 2")


def test_a_given_rig_names_the_sensors(tmp_path: Path) -> None:
    rig = load_rig(REPO / "recorders" / "rigs" / "paper-robot.toml")
    with pytest.raises(DflogError, match=r"has 7 sonars, the SONAR lines of .* 2"):
        imported(tmp_path, SONAR_LOG, rig=rig)
    _, rec = imported(tmp_path, RAW_LOG, rig=rig, force=True)
    assert rec.scans().frame_id == rig.laser.frame_id
    assert rec.rig == rig


def test_a_param_that_is_no_number_is_reported_and_skipped(tmp_path: Path) -> None:
    log = "PARAM robot_front_laser_max far nohost 0\nPARAM robot_name r2 nohost 0\n" + RAW_LOG
    summary, rec = imported(tmp_path, log)
    assert summary.problems == [f"{tmp_path / 'test.log'}:1: PARAM: robot_front_laser_max: "
                                "could not convert string to float: 'far'"]
    assert summary.skipped["malformed PARAM lines"] == 1 and summary.read["PARAM"] == 2
    assert rec.rig.laser.max_range == 50.0  # the default stands
    assert rec.scans().ranges[0].tolist()[:3] == [1.0, 2.0, np.inf]


def test_gzip_is_recognised_by_content_and_output_is_not_overwritten(tmp_path: Path) -> None:
    packed = tmp_path / "raw.dat"
    packed.write_bytes(gzip.compress(RAW_LOG.encode()))
    out = tmp_path / "out.mcap"
    import_carmen(packed, out)
    assert open_recording(out).channels["/scan"].message_count == 1
    with pytest.raises(DflogError, match="exists; pass --force"):
        import_carmen(packed, out)
    with pytest.raises(DflogError, match="no laser and no ODOM line"):
        import_carmen(write_log(tmp_path, "NEFF 3\n", "empty.log"), tmp_path / "e.mcap")
    assert not (tmp_path / "e.mcap").exists() and not (tmp_path / "e.mcap.partial").exists()


# ---------------------------------------------------------------------------------------------
# The shipped logs


@pytest.fixture(scope="module")
def shipped(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple]:
    out = tmp_path_factory.mktemp("carmen")
    result = {}
    for name in ("intel", "aces"):
        summary = import_carmen(CARMEN / f"{name}-corrected.log.gz", out / f"{name}.mcap")
        result[name] = (summary, open_recording(out / f"{name}.mcap"))
    return result


@pytest.mark.parametrize(("name", "scans", "no_returns", "repaired"), [
    ("intel", 910, 4172, True),  # Intel's stamps go back by up to 0.9 s
    ("aces", 440, 620, False),
])
def test_shipped_logs_import(shipped: dict, name: str, scans: int, no_returns: int,
                             repaired: bool) -> None:
    summary, rec = shipped[name]
    assert summary.read["FLASER"] == scans
    assert summary.skipped["ODOM echo lines (repeat the laser line's pose)"] == scans
    assert rec.channels["/scan"].message_count == scans
    assert rec.channels["/pose"].message_count == scans
    assert rec.channels["/tf"].message_count == scans
    laser = rec.scans()
    assert laser.ranges.shape == (scans, 180)
    assert int(np.isposinf(laser.ranges).sum()) == no_returns  # readings >= 50 m
    assert np.all(np.diff(laser.stamp_ns) > 0)
    assert np.array_equal(rec.poses()["stamp_ns"].to_numpy(), laser.stamp_ns)
    assert rec.session["poses"] == "laser lines (corrected)"
    assert any(note.startswith("timestamps:") for note in summary.notes) == repaired
    # a complete log comes in chunks of up to a minute: a scan every few seconds does not make
    # a chunk each, and the chunks follow one another
    with open(rec.path, "rb") as file:
        chunks = sorted(make_reader(file).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    spans = [c.message_end_time - c.message_start_time for c in chunks]
    assert max(spans) <= IMPORTED_CHUNK_SPAN_NS
    log_span = chunks[-1].message_end_time - chunks[0].message_start_time
    assert len(chunks) <= log_span // IMPORTED_CHUNK_SPAN_NS + 2


def laser_map(rec, resolution: float):
    """The laser LGM over the poses' bounding box and 2 m around it."""
    from analysis import BuildConfig, build_maps

    poses = rec.poses()
    x, y = poses["x"].to_numpy(), poses["y"].to_numpy()
    extent = (x.min() - 2.0, y.min() - 2.0, x.max() + 2.0, y.max() + 2.0)
    config = BuildConfig(resolution=resolution, snapshot="end", extent=extent)
    return build_maps(rec, config).grids["laser"]


# Measured at 10 cm (docs/importers.md): sharp share 0.81 (Intel) and 0.73 (ACES); occupied cells
# touching a non-occupied 4-neighbour 0.999 and 0.87.
@pytest.mark.parametrize(("name", "sharp_bar", "thin_bar"), [
    ("intel", 0.75, 0.97),
    ("aces", 0.68, 0.80),
])
def test_shipped_logs_build_sharp_thin_walled_laser_maps(shipped: dict, name: str,
                                                         sharp_bar: float,
                                                         thin_bar: float) -> None:
    grid = laser_map(shipped[name][1], 0.10)
    known = grid.prob[grid.known]
    sharp = np.mean((known < 0.1) | (known > 0.9))
    occupied = (grid.prob > 0.9) & grid.known
    # Distance (cells) from each occupied cell to the nearest other cell: 1 on a wall's face, so
    # a share near 1 means walls at most two cells thick.
    depth = ndimage.distance_transform_edt(occupied)
    thin = np.mean(depth[occupied] <= 1.0)
    assert occupied.sum() > 1000
    assert sharp >= sharp_bar
    assert thin >= thin_bar
