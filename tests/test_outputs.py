"""Nothing lost: outputs appear whole or not at all, an earlier output survives an interrupted
or failed run, two runs on one output are refused, --force is the same rule everywhere, and
hostile inputs (FIFOs, folders, binary files, non-finite numbers) are refused by name; and the
map_server files of a build read back, by map_server's own rule, as the grids they hold."""

from __future__ import annotations

import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml

from dflog.app.cli import main
from dflog.errors import DflogError
from dflog.recording.reader import open_recording
from dflog.recording.writer import RecordingWriter
from dflog.world.blueprint import load_map_server
from dflog.world.output_files import output_file, output_folder, output_lock
from recorders.importers.carmen import import_carmen
from recorders.session import EMULATED_RIG

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "recordings" / "env1" / "env1.mcap"


def test_output_file_is_unique_hidden_and_renamed_only_when_complete(tmp_path):
    target = tmp_path / "out.mcap"
    target.write_bytes(b"earlier")
    with pytest.raises(RuntimeError), output_file(target, force=True) as partial:
        assert partial.parent == tmp_path and partial.name.startswith(".out.mcap.")
        assert partial.name.endswith(".partial") and partial.exists()
        partial.write_bytes(b"half")
        raise RuntimeError("interrupted")
    assert target.read_bytes() == b"earlier"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]  # no partial, no lock
    with output_file(target, force=True) as first, output_file(tmp_path / "b", False) as second:
        assert first != second
        first.write_bytes(b"new")
    assert target.read_bytes() == b"new"
    with pytest.raises(DflogError, match=r"out\.mcap: the output exists; pass --force"), \
            output_file(target, force=False):
        pass


def test_a_second_run_on_the_same_output_is_refused_while_the_first_holds_it(tmp_path):
    target = tmp_path / "out.mcap"
    with output_file(target, force=False) as partial:
        partial.write_bytes(b"first")
        with pytest.raises(DflogError, match=rf"out\.mcap: another dflog run \(process "
                                             rf"{os.getpid()}\) is writing this output"), \
                output_file(target, force=True):
            pass
        assert partial.read_bytes() == b"first"  # the second run touched nothing
    assert target.read_bytes() == b"first"
    with output_lock(target):  # released: it can be taken again
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]


def test_many_threads_racing_for_one_output_leave_one_whole_file(tmp_path):
    target = tmp_path / "out.bin"
    outcomes: list[str] = []
    barrier = threading.Barrier(8)

    def run(k: int) -> None:
        barrier.wait()
        try:
            with output_file(target, force=True) as partial:
                partial.write_bytes(bytes([k]) * 100_000)
            outcomes.append("wrote")
        except DflogError as error:
            outcomes.append("refused" if "another dflog run" in str(error) else str(error))

    threads = [threading.Thread(target=run, args=(k,)) for k in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert set(outcomes) <= {"wrote", "refused"} and "wrote" in outcomes
    data = target.read_bytes()
    assert len(data) == 100_000 and len(set(data)) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bin"]


def test_output_folder_swaps_whole_and_keeps_the_earlier_one_on_failure(tmp_path):
    target = tmp_path / "maps"
    with output_folder(target, force=False) as partial:
        (partial / "a.txt").write_text("one")
    assert [p.name for p in target.iterdir()] == ["a.txt"]
    with pytest.raises(KeyboardInterrupt), output_folder(target, force=True) as partial:
        (partial / "b.txt").write_text("two")
        raise KeyboardInterrupt
    assert [p.name for p in target.iterdir()] == ["a.txt"]
    with output_folder(target, force=True) as partial:
        (partial / "b.txt").write_text("two")
    assert [p.name for p in target.iterdir()] == ["b.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps"]
    with pytest.raises(DflogError, match="the output exists; pass --force"), \
            output_folder(target, force=False):
        pass


@pytest.mark.parametrize("command", [
    ["simulate", "env1", "--out", "{out}", "--duration", "1"],
    ["recover", str(SHIPPED), "{out}"],
    ["import", "ros2", str(SHIPPED), "--out", "{out}"],
    ["view", str(SHIPPED), "--out", "{out}"],
])
def test_every_command_that_writes_a_file_refuses_an_existing_one_without_force(
        command, tmp_path, capsys):
    out = tmp_path / ("out.rrd" if command[0] == "view" else "out.mcap")
    out.write_bytes(b"earlier")
    argv = [part.format(out=out) for part in command]
    assert main(argv) == 2
    assert capsys.readouterr().err.strip().endswith(
        f"{out}: the output exists; pass --force to replace it")
    assert out.read_bytes() == b"earlier"


def test_view_into_an_existing_folder_is_refused(tmp_path, capsys):
    folder = tmp_path / "v.rrd"
    folder.mkdir()
    assert main(["view", str(SHIPPED), "--out", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "v.rrd: a folder, expected an .rrd file name" in err and "Traceback" not in err


def test_metrics_writes_nothing_when_no_recording_succeeds(tmp_path, capsys):
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(SHIPPED.read_bytes()[:-100])  # no footer
    out = tmp_path / "m.csv"
    assert main(["metrics", str(broken), str(broken.with_name("gone.mcap")), "--out", str(out),
                 "--workers", "1", "--no-progress"]) == 1
    assert "no recording succeeded (2 problem(s)): nothing written" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.mcap"]


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "pipe.toml"  # a name every input accepts (a blueprint needs .toml)
    os.mkfifo(path)
    return path


@pytest.mark.parametrize("command", [
    ["info", "{fifo}"],
    ["build", "{fifo}", "--out", "{tmp}/maps"],
    ["recover", "{fifo}", "{tmp}/fixed.mcap"],
    ["import", "ros2", "{mcap_fifo}", "--out", "{tmp}/x.mcap"],  # a bag must end in .mcap
    ["import", "carmen", "{fifo}", "--out", "{tmp}/x.mcap"],
    ["simulate", "{fifo}", "--out", "{tmp}/x.mcap"],
    ["record", "--rig", "{fifo}", "--out", "{tmp}/x.mcap"],
    ["record", "--rig", str(EMULATED_RIG), "--stations", "{fifo}", "--out", "{tmp}/x.mcap"],
    ["build", str(SHIPPED), "--out", "{tmp}/maps", "--filter-preset", "{fifo}"],
    ["metrics", str(SHIPPED), "--out", "{tmp}/m.csv", "--samples", "{fifo}"],
])
def test_a_fifo_as_any_input_is_refused_by_name_without_blocking(command, fifo, tmp_path,
                                                                  capsys):
    mcap_fifo = fifo.with_suffix(".mcap")
    os.mkfifo(mcap_fifo)
    argv = [part.format(fifo=fifo, mcap_fifo=mcap_fifo, tmp=tmp_path) for part in command]
    assert main(argv) in (2, 3, 4)  # the error type of the input: any, configuration, recording
    err = capsys.readouterr().err
    named = mcap_fifo if "{mcap_fifo}" in command else fifo
    assert f"{named}: a named pipe (FIFO), expected a" in err and "Traceback" not in err


def test_a_binary_stations_file_is_refused(tmp_path, capsys):
    stations = tmp_path / "stations.toml"
    stations.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff")
    assert main(["record", "--rig", str(EMULATED_RIG), "--stations", str(stations),
                 "--out", str(tmp_path / "x.mcap")]) == 3  # a ConfigError
    assert (capsys.readouterr().err.strip() == f"dflog record: error: {stations}: stations file "
            "is not UTF-8 text (byte 0); expected a text file")


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0"])
def test_record_refuses_a_duration_that_is_not_positive_and_finite(value, tmp_path, capsys):
    assert main(["record", "--rig", str(EMULATED_RIG), "--out", str(tmp_path / "x.mcap"),
                 "--duration", value]) == 2
    assert "expected a positive, finite number of seconds" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_non_finite_laser_clock_drift_is_refused(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    text = EMULATED_RIG.read_text()
    assert "clock_drift_ppm = 30.0" in text
    rig.write_text(text.replace("clock_drift_ppm = 30.0", "clock_drift_ppm = nan"))
    assert main(["emulate", str(rig), "--duration", "1"]) == 3  # a ConfigError
    assert ("emulation.laser.clock_drift_ppm: expected a number, got nan"
            in capsys.readouterr().err)


def test_emulate_refuses_a_file_as_its_folder(tmp_path, capsys):
    file = tmp_path / "file"
    file.write_text("x")
    assert main(["emulate", str(EMULATED_RIG), "--dir", str(file), "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert f"{file}: cannot make the folder for the device links" in err
    assert "Traceback" not in err


NON_FINITE_LOG = """\
ODOM 0.0 0.0 0.0 0.5 0 0 9.0 host 9.0
FLASER 4 1.0 2.0 3.0 4.0 0.5 0.0 0.0 0.5 0.0 0.0 10.0 host 10.0
ODOM inf 0.0 0.0 0.5 0 0 10.0 host 10.0
ODOM 1.0 0.0 nan 0.5 0 0 10.5 host 10.5
ODOM 1.0 0.0 0.0 0.5 0 0 nan host nan
FLASER 4 1.0 2.0 3.0 4.0 0.5 0.0 0.0 0.5 0.0 0.0 inf host 10.0
ODOM 1.5 0.0 0.0 0.5 0 0 11.0 host 11.0
"""


def test_non_finite_carmen_poses_and_times_are_counted_and_not_written(tmp_path):
    log = tmp_path / "nan.log"
    log.write_text(NON_FINITE_LOG)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy RuntimeWarning either
        summary = import_carmen(log, tmp_path / "out.mcap")
    report = summary.report()
    assert "skipped: 1 malformed FLASER lines, 3 malformed ODOM lines" in report
    for line, what in ((3, "ODOM: pose inf 0.0 0.0"), (4, "ODOM: pose 1.0 0.0 nan"),
                       (5, "ODOM: timestamp nan"), (6, "FLASER: timestamp inf")):
        assert f"{log}:{line}: {what}: expected finite numbers" in report
    rec = open_recording(tmp_path / "out.mcap")
    # what is written is the one good FLASER line and its pose (a corrected log)
    assert rec.poses()[["stamp_ns", "x", "y", "theta"]].rows() == [(10 * 10**9, 0.5, 0.0, 0.0)]
    assert rec.scans().stamp_ns.tolist() == [10 * 10**9]


def test_an_interrupted_build_leaves_the_earlier_build_exactly_as_it_was(tmp_path):
    from analysis.rebuild import BuildConfig, build_maps

    out = tmp_path / "maps"
    build_maps(SHIPPED, BuildConfig(snapshot="end"), out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def interrupt(done: int, total: int) -> None:
        if done > 200:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_maps(SHIPPED, BuildConfig(snapshot="reading"), out, interrupt, force=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps"]
    shutil.rmtree(out)


# -- map_server exports read back as their grids mean --------------------------------------------


def read_as_map_server(yaml_path: Path) -> np.ndarray:
    """int8 [H, W] (row 0 at the bottom) of a trinary map as map_server reads it: p = (255 -
    pixel) / 255 (pixel / 255 with negate), occupied (100) above occupied_thresh, free (0) below
    free_thresh, unknown (-1) between."""
    keys = yaml.safe_load(yaml_path.read_text())
    assert keys["mode"] == "trinary"
    magic, size, depth, pixels = (yaml_path.parent / keys["image"]).read_bytes().split(b"\n", 3)
    assert (magic, depth) == (b"P5", b"255")
    width, height = map(int, size.split())
    value = np.frombuffer(pixels, np.uint8).reshape(height, width).astype(np.float64)
    p = value / 255.0 if keys["negate"] else (255.0 - value) / 255.0
    data = np.full(value.shape, -1, np.int8)
    data[p > keys["occupied_thresh"]] = 100
    data[p < keys["free_thresh"]] = 0
    return data[::-1]


def assert_exports_read_back(out: Path, grids: dict) -> None:
    for name, grid in grids.items():
        read = read_as_map_server(out / f"{name}.yaml")
        free = grid.known & (grid.prob < 0.5)
        occupied = grid.known & (grid.prob > 0.5)
        np.testing.assert_array_equal(read == 0, free, err_msg=name)
        np.testing.assert_array_equal(read == 100, occupied, err_msg=name)
        np.testing.assert_array_equal(read == -1, ~(free | occupied), err_msg=name)
        keys = yaml.safe_load((out / f"{name}.yaml").read_text())
        f = grid.frame
        assert keys["resolution"] == f.resolution and read.shape == (f.height, f.width)
        assert keys["origin"] == [f.origin_x, f.origin_y, 0.0]


def test_a_sonar_only_build_exports_its_free_cells_as_free(tmp_path: Path) -> None:
    from analysis.rebuild import BuildConfig, build_maps

    sonar_only = tmp_path / "sonar-only.mcap"
    rec = open_recording(SHIPPED)
    with RecordingWriter(sonar_only, session=rec.session, rig_text=rec.rig.to_toml(),
                         blueprint=rec.blueprint) as writer:
        for topic, log_time_ns, message in rec.messages():
            if topic != "/scan":  # the laser never was
                writer.write(topic, message, log_time_ns)
    out = tmp_path / "maps"
    result = build_maps(sonar_only, BuildConfig(snapshot="end"), out)
    assert set(result.grids) == {"sonar", "conventional", "df_sonar", "fused"}
    fused = result.grids["fused"]
    # the sonar's trust floor keeps every fused cell at 0.2 or more: a percent threshold of
    # 0.196 would have called none of them free
    assert fused.prob[fused.known].min() == pytest.approx(0.2)
    assert (fused.known & (fused.prob < 0.5)).sum() > 1000
    assert_exports_read_back(out, result.grids)
    assert (read_as_map_server(out / "fused.yaml") == 0).sum() > 1000


def test_every_grid_of_a_build_reads_back_as_its_grid(tmp_path: Path) -> None:
    from analysis.rebuild import BuildConfig, build_maps

    result = build_maps(SHIPPED, BuildConfig(snapshot="end"), tmp_path / "maps")
    assert set(result.grids) == {"sonar", "laser", "conventional", "df_sonar", "df_laser",
                                 "fused"}
    assert_exports_read_back(tmp_path / "maps", result.grids)
    assert load_map_server(tmp_path / "maps" / "fused.yaml").data.tolist() == \
        result.grids["fused"].trinary().data.tolist()
    for name, grid in result.grids.items():  # the .npz: the grid itself, with plain numpy
        with np.load(tmp_path / "maps" / f"{name}.npz") as arrays:  # no pickles allowed
            assert sorted(arrays.files) == ["height", "known", "origin_x", "origin_y", "prob",
                                            "resolution", "row0", "width"]
            assert arrays["prob"].dtype == np.float64 and arrays["known"].dtype == bool
            np.testing.assert_array_equal(arrays["prob"], grid.prob)
            np.testing.assert_array_equal(arrays["known"], grid.known)
            f = grid.frame
            assert (float(arrays["origin_x"]), float(arrays["origin_y"]),
                    float(arrays["resolution"]), int(arrays["width"]), int(arrays["height"])) \
                == (f.origin_x, f.origin_y, f.resolution, f.width, f.height)
            assert arrays["prob"].shape == (f.height, f.width) and str(arrays["row0"]) == "bottom"
    # row 0 at the bottom: the blueprint's start cell (col, row) is a cell the robot stood in
    col, row = open_recording(SHIPPED).blueprint.start_cell
    with np.load(tmp_path / "maps" / "laser.npz") as arrays:
        assert arrays["known"][row, col] and arrays["prob"][row, col] < 0.5
