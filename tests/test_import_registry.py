"""A new input format for `dflog import` is one module and one registration
(recorders/importers/formats.py): a toy format, registered here, imports from the command line
with the options every format shares."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from dflog.app.cli import main
from dflog.recording.messages import PoseStamped
from dflog.recording.reader import open_recording
from dflog.recording.writer import RecordingWriter
from dflog.world.output_files import output_file
from recorders.importers import ImportSummary
from recorders.importers.formats import FORMATS, ImportFormat, ImportRequest, register


def _pose_lines_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("poses", type=Path, help="lines of 't x y theta'")


def _import_pose_lines(args: argparse.Namespace, request: ImportRequest) -> ImportSummary:
    """The toy importer: each line 't x y theta' (s, m, m, rad) is a pose on /pose."""
    summary = ImportSummary(source=args.poses.name)
    rows = [tuple(map(float, line.split()))
            for line in args.poses.read_text(encoding="utf-8").splitlines()]
    stamps = [round(t * 1e9) for t, *_ in rows]
    window = request.window.resolve(stamps[0], stamps[-1], str(args.poses))
    with output_file(request.out, request.force) as partial, RecordingWriter(partial) as writer:
        for stamp_ns, (_, x, y, theta) in zip(stamps, rows, strict=True):
            if not window.contains(stamp_ns):
                summary.skip("outside --start/--end")
                continue
            writer.write("/pose", PoseStamped.planar(stamp_ns, "odom", x, y, theta), stamp_ns)
            summary.written["/pose"] += 1
    return summary


POSE_LINES = ImportFormat(
    name="pose-lines", help="poses as lines of 't x y theta'",
    description="Convert a text file of poses into a recording.",
    selection_help="--topics and --exclude match /pose.",
    add_arguments=_pose_lines_arguments, run=_import_pose_lines, takes_rig=False)


def test_a_registered_format_imports_from_the_command_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        ) -> None:
    monkeypatch.setitem(FORMATS, POSE_LINES.name, POSE_LINES)
    source = tmp_path / "poses.txt"
    source.write_text("1.0 0.0 0.0 0.0\n1.5 0.5 0.0 0.1\n2.0 1.0 0.25 0.2\n", encoding="utf-8")
    out = tmp_path / "poses.mcap"
    assert main(["import", "pose-lines", str(source), "--out", str(out)]) == 0
    report = capsys.readouterr().out
    assert "written: 3 /pose" in report and f"wrote {out}" in report
    poses = open_recording(out).poses()
    assert poses["x"].to_list() == [0.0, 0.5, 1.0]
    assert poses["stamp_ns"].to_list() == [10**9, 15 * 10**8, 2 * 10**9]
    # the options every format shares come with the registration: --force, the selection
    assert main(["import", "pose-lines", str(source), "--out", str(out)]) == 2
    assert "pass --force" in capsys.readouterr().err
    assert main(["import", "pose-lines", str(source), "--out", str(out), "--force",
                 "--start", "0.5"]) == 0
    assert open_recording(out).poses()["x"].to_list() == [0.5, 1.0]
    assert "skipped: 1 outside --start/--end" in capsys.readouterr().out


def test_the_shipped_formats_and_a_taken_name(monkeypatch: pytest.MonkeyPatch) -> None:
    assert list(FORMATS) == ["carmen", "rosbag", "table"]
    assert FORMATS["rosbag"].aliases == ("ros2",)
    with pytest.raises(ValueError, match="'ros2' is registered already"):
        register(ImportFormat(name="ros2", help="", description="", selection_help="",
                              add_arguments=_pose_lines_arguments, run=_import_pose_lines))
    assert "ros2" not in FORMATS
