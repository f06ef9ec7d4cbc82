"""Table importer: the shipped 8-sonar example gives the readings its files hold, the mapping's
choices (spacing, units, time base, delimiter, poses in the sonar file) do what they say, and a
bad mapping or a bad row is refused naming the key or the line."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dflog.app.cli import main
from dflog.errors import DflogError
from dflog.recording.messages import quaternion_to_yaw
from dflog.recording.reader import open_recording
from recorders.importers.table import import_table, load_table_mapping, parse_table_mapping

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "recorders" / "importers" / "examples" / "pioneer8" / "mapping.toml"
START_NS = 1_709_647_200 * 10**9  # 2024-03-05T14:00:00Z


@pytest.fixture(scope="module")
def example(tmp_path_factory: pytest.TempPathFactory) -> tuple:
    out = tmp_path_factory.mktemp("table") / "pioneer8.mcap"
    summary = import_table(str(EXAMPLE), str(out))
    return summary, open_recording(out)


def test_the_example_gives_the_readings_of_its_files(example: tuple) -> None:
    summary, rec = example
    assert summary.read == {"sonar.txt rounds": 12, "poses.txt poses": 25}
    assert summary.written["/sonar/s1"] == 12 and summary.written["/pose"] == 25
    assert not summary.skipped and not summary.notes
    sonar = rec.sonar()
    # sonar.txt line 6: "0.4 864 1150 1844 2472 2472 2244 1411 1064"
    row = sonar.filter(stamp_ns=START_NS + 400_000_000)
    assert row["topic"].to_list() == [f"/sonar/s{i}" for i in range(1, 9)]
    assert row["range_m"].to_list() == pytest.approx(
        [0.864, 1.150, 1.844, 2.472, 2.472, 2.244, 1.411, 1.064], abs=1e-6)
    # line 2: s4 and s5 read 5110, no echo.
    first = sonar.filter(stamp_ns=START_NS)["range_m"].to_list()
    assert first[3] == first[4] == math.inf
    assert set(sonar["max_range"].to_list()) == {5.0}
    assert sonar["field_of_view"].to_list() == pytest.approx([math.radians(30.0)] * 96)
    # poses.txt line "1.15 1100 0 15": mm and tenths of a degree.
    pose = rec.poses().filter(stamp_ns=START_NS + 1_150_000_000)
    assert (pose["x"][0], pose["y"][0]) == (1.1, 0.0)
    assert pose["theta"][0] == pytest.approx(math.radians(1.5))
    assert set(rec.poses()["frame_id"].to_list()) == {"odom"}


def test_the_example_rig_is_the_pioneer_front_ring(example: tuple) -> None:
    _, rec = example
    rig = rec.rig
    assert rig.name == "pioneer8-example" and rig.firing.order == tuple(
        f"s{i}" for i in range(1, 9))
    s3 = rig.sonar("s3")
    assert (s3.mount.x, s3.mount.y, s3.mount.yaw) == pytest.approx((0.148, 0.078,
                                                                     math.radians(30)))
    assert (s3.beta, s3.min_range, s3.max_range) == (pytest.approx(math.radians(15)), 0.0, 5.0)
    frames = {t.child_frame_id: (t.x, t.y) for t in rec.transforms()}
    assert frames["sonar_s8"] == pytest.approx((0.069, -0.136))


def write_log(folder: Path, mapping: str, sonar: str, poses: str | None = None) -> Path:
    (folder / "sonar.csv").write_text(sonar)
    if poses is not None:
        (folder / "poses.txt").write_text(poses)
    path = folder / "mapping.toml"
    path.write_text(mapping)
    return path


TWO_SONARS = """
[time]
unit = "ms"
{time}

[sonar]
file = "sonar.csv"
delimiter = ","
time_column = 1
range_unit = "cm"
no_echo = 0
max_range = 4.0
beta_deg = 12.0
{sonar}

[[sonar.channel]]
column = 3
bearing_deg = 45

[[sonar.channel]]
name = "right"
column = 2
bearing_deg = -45
beta_deg = 20.0
max_range = 3.0

{pose}
"""
SAME_FILE_POSES = """
[pose]
time_column = 1
x_column = 4
y_column = 5
theta_column = 6
length_unit = "m"
angle_unit = "deg"
frame = "map"
"""


def mapping_text(time: str = 'base = "absolute"', sonar: str = "",
                 pose: str = SAME_FILE_POSES) -> str:
    return TWO_SONARS.format(time=time, sonar=sonar, pose=pose)


def test_columns_units_spacing_and_poses_in_the_sonar_file(tmp_path: Path) -> None:
    log = ("# t_ms, right_cm, left_cm, x, y, heading_deg\n"
           "1700000000000, 120, 0, 1.5, 2.0, 90\n"
           "1700000000100, 350, 250.5, 1.6, 2.0, 90\n")
    path = write_log(tmp_path, mapping_text(sonar="spacing_s = 0.02"), log)
    summary = import_table(path, tmp_path / "out.mcap")
    rec = open_recording(tmp_path / "out.mcap")
    sonar = rec.sonar()
    t0 = 1_700_000_000 * 10**9
    # Firing order = channel order: s1 (column 3) at the round's time, right 20 ms later.
    s1, right = sonar.filter(topic="/sonar/s1"), sonar.filter(topic="/sonar/right")
    assert s1["stamp_ns"].to_list() == [t0, t0 + 100_000_000]
    assert right["stamp_ns"].to_list() == [t0 + 20_000_000, t0 + 120_000_000]
    assert s1["range_m"].to_list() == [math.inf, pytest.approx(2.505)]  # 0 = no echo
    assert right["range_m"].to_list() == [pytest.approx(1.2), math.inf]  # 3.5 m > max 3 m
    assert right["field_of_view"][0] == pytest.approx(math.radians(40))
    poses = rec.poses()
    assert poses["x"].to_list() == [1.5, 1.6] and set(poses["frame_id"]) == {"map"}
    assert poses["theta"][0] == pytest.approx(math.pi / 2)
    assert rec.rig.sonar("right").mount.yaw == pytest.approx(-math.pi / 4)
    assert rec.rig.firing.spacing == 0.02
    assert not summary.notes


def test_a_pose_file_may_count_time_in_its_own_unit(tmp_path: Path) -> None:
    log = "1700000000000, 120, 100\n1700000000500, 121, 101\n"
    pose_block = SAME_FILE_POSES.replace("[pose]\n", '[pose]\nfile = "poses.txt"\n'
                                         'time_unit = "s"\n').replace("x_column = 4",
                                         "x_column = 2").replace("y_column = 5", "y_column = 3"
                                         ).replace("theta_column = 6", "theta_column = 4")
    path = write_log(tmp_path, mapping_text(pose=pose_block), log,
                     poses="1700000000.25 1.0 2.0 0\n")
    import_table(path, tmp_path / "out.mcap")
    rec = open_recording(tmp_path / "out.mcap")
    assert rec.poses()["stamp_ns"].to_list() == [1_700_000_000_250_000_000]
    assert rec.sonar()["stamp_ns"].to_list()[-1] == 1_700_000_000_500_000_000


def test_zero_is_invalid_unless_it_is_the_no_echo_value(tmp_path: Path) -> None:
    log = "1700000000000, 0, -5, 0, 0, 0\n"
    path = write_log(tmp_path, mapping_text().replace("no_echo = 0", "no_echo = 9999"), log)
    import_table(path, tmp_path / "out.mcap")
    ranges = open_recording(tmp_path / "out.mcap").sonar()["range_m"].to_list()
    assert all(math.isnan(r) for r in ranges) and len(ranges) == 2


def test_times_before_2000_are_noted_and_a_relative_start_is_added(tmp_path: Path) -> None:
    log = "0, 120, 100, 0, 0, 0\n500, 121, 101, 0.1, 0, 0\n"
    path = write_log(tmp_path, mapping_text(), log)
    summary = import_table(path, tmp_path / "a.mcap")
    assert any("1970-01-01 00:00:00 UTC, before 2000: a relative clock?" in note
               for note in summary.notes)
    path = write_log(tmp_path, mapping_text(time='base = "relative"\nstart = 0'), log)
    assert any("before 2000: a relative clock? (check [time] start in" in note
               for note in import_table(path, tmp_path / "z.mcap").notes)
    relative = 'base = "relative"\nstart = 1700000000.5'
    path = write_log(tmp_path, mapping_text(time=relative), log)
    import_table(path, tmp_path / "b.mcap")
    stamps = open_recording(tmp_path / "b.mcap").poses()["stamp_ns"].to_list()
    assert stamps == [1_700_000_000_500_000_000, 1_700_000_001_000_000_000]


def test_bad_rows_are_listed_and_skipped(tmp_path: Path) -> None:
    log = ("1700000000000, 120, 100, 0, 0, 0\n"
           "1700000000100, 12O, 100, 0, 0, 0\n"
           "1700000000200, 120\n"
           "1699999999000, 120, 100, 0, 0, 0\n"
           "1700000000300, 120, 100, 0, 0, 0\n")
    path = write_log(tmp_path, mapping_text(), log)
    summary = import_table(path, tmp_path / "out.mcap")
    assert summary.read["sonar.csv rounds"] == 2
    assert summary.read["sonar.csv poses"] == 3  # line 2 holds a good pose
    assert summary.skipped["sonar.csv lines with a field that is no number"] == 1
    assert summary.skipped["sonar.csv lines with too few columns"] == 2  # sonar and poses
    assert summary.skipped["sonar.csv lines whose time goes backwards"] == 2
    assert any(p.endswith("sonar.csv:2: could not convert string to float: '12O'")
               for p in summary.problems)
    assert any("sonar.csv:3: 2 columns, expected at least 3" in p for p in summary.problems)


@pytest.mark.parametrize(("change", "message"), [
    (("unit = \"ms\"", "unit = \"min\""), r"time\.unit: expected one of 's', 'ms'"),
    (('base = "absolute"', 'base = "relative"'), r"time\.start: missing key"),
    (('base = "absolute"', 'base = "relative"\nstart = 2024-03-05T14:00:00'),
     r"time\.start: 2024-03-05 14:00:00 has no UTC offset"),
    (("column = 3", "column = 0"), r"sonar\.channel\[0\]\.column: expected an integer >= 1"),
    (("column = 3", "column = 2"), r"sonar\.channel\[1\]\.column: column 2 is already read"),
    (("bearing_deg = 45", "bearing = 45"), r"sonar\.channel\[0\]\.bearing: unknown key"),
    (('range_unit = "cm"', 'range_unit = "inch"'), r"sonar\.range_unit: expected one of"),
    (("beta_deg = 20.0", "beta_deg = 95.0"), r"sonar\.channel\[1\]\.beta_deg: 95\.0 must be"),
    (("max_range = 4.0\n", ""), r"sonar\.channel\[0\]\.max_range: missing key \(give it"),
    (('delimiter = ","', 'delimiter = ", "'), r"sonar\.delimiter: expected \"whitespace\""),
    (('angle_unit = "deg"', 'angle_unit = "grad"'), r"pose\.angle_unit: expected one of"),
    (('x_column = 4', 'x_column = 4\nskip_lines = 1'), r"pose: delimiter, comment and"),
])
def test_bad_mappings_are_refused_naming_the_key(tmp_path: Path, change: tuple[str, str],
                                                 message: str) -> None:
    text = mapping_text().replace(*change, 1)
    assert text != mapping_text()
    with pytest.raises(DflogError, match=r"^m\.toml: " + message):
        parse_table_mapping(text, "m.toml", tmp_path)


def test_a_missing_log_file_is_named(tmp_path: Path) -> None:
    path = tmp_path / "mapping.toml"
    path.write_text(mapping_text())
    assert load_table_mapping(path).sonar_file.path == tmp_path / "sonar.csv"
    with pytest.raises(DflogError, match=r"sonar\.csv: no such file \(named in the mapping\)"):
        import_table(path, tmp_path / "out.mcap")


def test_the_command_line_imports_a_table(tmp_path: Path,
                                          capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "p8.mcap"
    assert main(["import", "table", str(EXAMPLE), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "written: 25 /pose, 12 /sonar/s1" in printed and printed.endswith(f"wrote {out}\n")
    import_table(EXAMPLE, tmp_path / "python.mcap")
    assert out.read_bytes() == (tmp_path / "python.mcap").read_bytes()


@pytest.mark.parametrize("which", ["sonar", "pose"])
def test_a_log_file_that_is_a_fifo_is_refused_at_once(tmp_path: Path, which: str) -> None:
    """A FIFO would block open() until a writer comes: refused by name, in a process of its own
    so that a hang fails the test instead of stopping the suite."""
    pose_block = SAME_FILE_POSES.replace("[pose]\n", '[pose]\nfile = "poses.txt"\n')
    path = write_log(tmp_path, mapping_text(pose=pose_block),
                     "1700000000000, 120, 100, 0, 0, 0\n", poses="1700000000000 0 0 0 0 0\n")
    fifo = tmp_path / ("sonar.csv" if which == "sonar" else "poses.txt")
    fifo.unlink()
    os.mkfifo(fifo)
    done = subprocess.run([sys.executable, "-m", "dflog.app.cli", "import", "table", str(path),
                           "--out", str(tmp_path / "out.mcap")], capture_output=True, text=True,
                          timeout=300, cwd=REPO)  # the timeout is a hang, not a speed bound
    assert (done.returncode, done.stdout) == (DflogError.exit_code, "")
    assert done.stderr == (f"dflog import: error: {fifo}: a named pipe (FIFO), expected a text "
                           "log (named in the mapping) (a regular file)\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mapping.toml", "poses.txt",
                                                          "sonar.csv"]


def test_poses_that_are_no_finite_number_are_skipped_and_counted(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    log = ("1700000000000, 120, 100, 0, 0, 0\n"
           "1700000000100, 120, 100, nan, 0, 0\n"
           "1700000000200, 120, 100, 0.2, inf, -inf\n"
           "1700000000300, 120, 100, 0.3, 0, 0\n")
    path = write_log(tmp_path, mapping_text(), log)
    out = tmp_path / "out.mcap"
    assert main(["import", "table", str(path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    rec = open_recording(out)
    assert rec.poses()["x"].to_list() == [0.0, 0.3]
    assert rec.sonar().height == 8  # every reading of the four rows
    reason = "sonar.csv poses that are no finite number"
    assert f"skipped: 2 {reason}\n" in printed
    assert f"  {path.parent / 'sonar.csv'}:2: x 'nan': expected finite numbers\n" in printed
    assert f"  {path.parent / 'sonar.csv'}:3: y 'inf', theta '-inf': expected finite " \
           "numbers\n" in printed
    assert "read: 2 sonar.csv poses, 4 sonar.csv rounds\n" in printed
    assert main(["info", str(out)]) == 0
    assert f"skipped: 2 {reason}" in capsys.readouterr().out
    assert rec.metadata["dflog.import"][f"skipped.{reason}"] == "2"


def test_sonar_readings_that_are_no_finite_number_are_skipped_and_counted(
        tmp_path: Path) -> None:
    log = ("1700000000000, 120, nan, 0, 0, 0\n"
           "1700000000100, inf, 100, 0, 0, 0\n")
    path = write_log(tmp_path, mapping_text(), log)
    summary = import_table(path, tmp_path / "out.mcap")
    sonar = open_recording(tmp_path / "out.mcap").sonar()
    # column 2 is "right", column 3 is s1: row 1 keeps right, row 2 keeps s1
    assert list(zip(sonar["topic"], sonar["range_m"], strict=True)) == [
        ("/sonar/right", pytest.approx(1.2)), ("/sonar/s1", pytest.approx(1.0))]
    assert summary.skipped == {"sonar.csv sonar readings that are no finite number": 2}
    assert summary.problems == [
        f"{tmp_path / 'sonar.csv'}:1: sonar s1 reads 'nan': expected a finite range",
        f"{tmp_path / 'sonar.csv'}:2: sonar right reads 'inf': expected a finite range"]


def test_a_log_whose_every_sonar_reading_is_nan_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    log = "1700000000000, nan, NaN, 0, 0, 0\n1700000000100, nan, nan, 0, 0, 0\n"
    path = write_log(tmp_path, mapping_text(), log)
    out = tmp_path / "out.mcap"
    assert main(["import", "table", str(path), "--out", str(out)]) == DflogError.exit_code
    printed = capsys.readouterr()
    assert printed.out == "" and printed.err == (
        f"dflog import: error: {tmp_path / 'sonar.csv'}: no sonar reading is a finite number "
        f"(4 NaN or inf in 2 rows); expected ranges in the mapping's range_unit (see the "
        f"mapping {path})\n")
    assert not out.exists()


def test_each_pose_is_followed_by_its_tf(example: tuple) -> None:
    summary, rec = example
    assert summary.written["/tf"] == rec.channels["/tf"].message_count == 25
    poses = rec.poses()
    tfs = [(log_ns, tf.transforms) for _, log_ns, tf in rec.messages(["/tf"])]
    assert [log_ns for log_ns, _ in tfs] == poses["log_time_ns"].to_list()
    assert [(t.frame_id, t.child_frame_id, t.stamp_ns, t.x, t.y) for _, (t,) in tfs] == [
        ("odom", rec.rig.base_frame, *row) for row in poses.select("stamp_ns", "x", "y").rows()]
    # poses.txt line "1.15 1100 0 15": the transform turns as the pose does
    (turned,) = [t for _, (t,) in tfs if t.stamp_ns == START_NS + 1_150_000_000]
    assert quaternion_to_yaw(turned.qx, turned.qy, turned.qz, turned.qw) == pytest.approx(
        math.radians(1.5))


def test_a_time_beyond_2262_is_skipped_and_a_range_stored_as_zero_is_invalid(
        tmp_path: Path) -> None:
    """Found by tests/test_fuzz.py: ns since 1970 beyond int64 overflowed, and a range so small
    that Range's float32 holds 0 was written as an echo at 0 m."""
    log = ("1700000000000, 1e-60, 100, 0, 0, 0\n"
           "9223372036855, 120, 100, 0, 0, 0\n")
    path = write_log(tmp_path, mapping_text(), log)
    summary = import_table(path, tmp_path / "out.mcap")
    assert summary.skipped == {"sonar.csv lines after 2262": 2}  # the sonar and the pose row
    right = open_recording(tmp_path / "out.mcap").sonar().filter(topic="/sonar/right")
    assert math.isnan(right["range_m"][0])


def test_a_dropped_line_counts_once_whatever_its_readings(tmp_path: Path) -> None:
    # Row 3 goes back in time and has a NaN reading: it is one line dropped, not also a reading.
    log = ("1700000000000, 120, 100, 0, 0, 0\n"
           "1700000000200, 120, 100, 0, 0, 0\n"
           "1700000000100, nan, 100, 0, 0, 0\n")
    path = write_log(tmp_path, mapping_text(), log)
    summary = import_table(path, tmp_path / "out.mcap")
    assert "sonar.csv sonar readings that are no finite number" not in summary.skipped
    assert summary.skipped["sonar.csv lines whose time goes backwards"] >= 1
