"""dflog cut: the messages of a window and a set of topics, byte for byte, chunk by chunk.

Everything is read back with ``mcap``'s own reader, not dflog's: the cut must be an ordinary
MCAP file, and its messages the source's records (channel, log time, publish time, sequence,
data). The window keeps ``start <= log time < end``.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from dflog.app.cli import main
from dflog.errors import DflogError, RecordingError
from dflog.recording.contract import CUT_METADATA, TF_STATIC
from dflog.recording.cut import cut_recording
from dflog.recording.reader import open_recording
from dflog.recording.selection import TopicFilter, WindowRequest

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "recordings" / "env1" / "env1.mcap"
FIRST = 1_704_186_000_000_000_000  # env1's first log time
SPAN = ("it spans 0..120.680 s (@1704186000..@1704186120.679899381, "
        "2024-01-02T09:00:00.000Z..2024-01-02T09:02:00.679Z)")
TOPICS = ("/events, /pose, /pose/truth, /scan, /sonar/s1, /sonar/s2, /sonar/s3, /sonar/s4, "
          "/sonar/s5, /sonar/s6, /sonar/s7, /tf, /tf_static")

Record = tuple[str, int, int, int, bytes]  # topic, log time, publish time, sequence, data


def records(path: Path) -> list[Record]:
    """Every message of ``path`` as mcap's reader gives it, in file order."""
    with open(path, "rb") as file:
        return [(channel.topic, message.log_time, message.publish_time, message.sequence,
                 bytes(message.data))
                for _, channel, message in make_reader(file).iter_messages(log_time_order=False)]


def file_records(path: Path) -> tuple[dict, dict, dict]:
    """(metadata by name, attachments by name, the summary) of ``path``, by mcap's reader."""
    with open(path, "rb") as file:
        reader = make_reader(file)
        return ({m.name: m.metadata for m in reader.iter_metadata()},
                {a.name: (a.media_type, a.log_time, a.create_time, a.data)
                 for a in reader.iter_attachments()}, reader.get_summary())


@pytest.fixture(scope="module")
def source() -> list[Record]:
    return records(SHIPPED)


def scan_time(source: list[Record], index: int) -> int:
    return [r[1] for r in source if r[0] == "/scan"][index]


def unix(ns: int) -> str:
    """``@SECONDS`` to the nanosecond."""
    return f"@{ns // 10**9}.{ns % 10**9:09d}"


def test_a_window_keeps_the_same_messages_byte_for_byte(
        tmp_path: Path, source: list[Record], capsys: pytest.CaptureFixture) -> None:
    start, end = scan_time(source, 100), scan_time(source, 400)  # exact log times of scans
    out = tmp_path / "part.mcap"
    assert main(["cut", str(SHIPPED), "--start", unix(start), "--end", unix(end), "--out",
                 str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.endswith(f"wrote {out}\n")
    cut = records(out)
    inside = [r for r in source if start <= r[1] < end]
    # every message in the window, in the source's order, as it was; nothing else but the
    # latched /tf_static carried to the window's start
    assert [r for r in cut if r[0] != TF_STATIC] == [r for r in inside if r[0] != TF_STATIC]
    assert all(start <= r[1] < end for r in cut)
    scans = [r[1] for r in cut if r[0] == "/scan"]
    assert scans[0] == start and scans[-1] < end and len(scans) == 300  # start in, end out
    assert f"kept {len(cut)} of {len(source)} messages on 13 channels" in printed


def test_chunks_wholly_inside_are_copied_as_they_were(tmp_path: Path) -> None:
    out = tmp_path / "part.mcap"
    report = cut_recording(SHIPPED, out, window=WindowRequest.parse("10", "60.5"))
    assert report.copied_chunks >= 40 and report.rebuilt_chunks == 2  # the window's two ends

    def chunk_bytes(path: Path) -> list[bytes]:
        summary = file_records(path)[2]
        data = path.read_bytes()
        return [data[c.chunk_start_offset:c.chunk_start_offset + c.chunk_length]
                for c in summary.chunk_indexes]

    original = set(chunk_bytes(SHIPPED))
    copied = [chunk for chunk in chunk_bytes(out) if chunk in original]
    assert len(copied) == report.copied_chunks


def test_a_cut_after_the_first_tf_static_still_carries_the_rig(
        tmp_path: Path, source: list[Record]) -> None:
    out = tmp_path / "late.mcap"
    cut_recording(SHIPPED, out, window=WindowRequest.parse("30", None))
    start = FIRST + 30 * 10**9
    statics = [r for r in source if r[0] == TF_STATIC]
    assert statics and all(r[1] < start for r in statics)
    # re-logged at the window's start; publish time, sequence and data as they were
    assert [r for r in records(out) if r[0] == TF_STATIC] == [
        (TF_STATIC, start, *r[2:]) for r in statics]
    metadata, attachments, _ = file_records(out)
    source_metadata, source_attachments, _ = file_records(SHIPPED)
    assert attachments == source_attachments  # rig.toml and blueprint.toml, as they were
    assert {k: v for k, v in metadata.items() if k != CUT_METADATA} == source_metadata
    assert metadata[CUT_METADATA] == {"source_file": "env1.mcap", "start_ns": str(start),
                                      "end_ns": "", "topics": "", "exclude": ""}
    recording = open_recording(out)
    assert recording.rig == open_recording(SHIPPED).rig
    assert {t.child_frame_id for t in recording.transforms()} == \
        {t.child_frame_id for t in open_recording(SHIPPED).transforms()}


def test_topic_globs_keep_and_drop_what_they_say(tmp_path: Path, source: list[Record]) -> None:
    out = tmp_path / "sonar.mcap"
    cut_recording(SHIPPED, out, TopicFilter(("/sonar/*", "/scan"), ("/sonar/s7",)))
    wanted = {f"/sonar/s{i}" for i in range(1, 7)} | {"/scan"}
    assert records(out) == [r for r in source if r[0] in wanted]
    summary = file_records(out)[2]
    assert {c.topic for c in summary.channels.values()} == wanted
    assert {s.name for s in summary.schemas.values()} == {"sensor_msgs/msg/Range",
                                                           "sensor_msgs/msg/LaserScan"}


def test_info_mcap_and_a_build_read_the_cut(tmp_path: Path,
                                            capsys: pytest.CaptureFixture) -> None:
    from analysis import build_maps
    from analysis.rebuild.config import BuildConfig

    out = tmp_path / "part.mcap"
    assert main(["cut", str(SHIPPED), "--start", "10", "--end", "60.5", "--exclude",
                 "/pose/truth", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    info = capsys.readouterr().out
    assert "start        2024-01-02 09:00:10.000 UTC\nduration     50.43 s" in info
    assert "/pose/truth" not in info
    assert "problems     none" in info and "rig          paper-robot" in info
    with open(out, "rb") as file:  # every CRC, by mcap's own stream reader
        assert sum(1 for _ in StreamReader(file, validate_crcs=True).records) > 0
    result = build_maps(out, BuildConfig(snapshot="end"))
    assert result.grids["sonar"].known.sum() > 1000 and result.grids["laser"].known.sum() > 1000
    assert result.report.counts["laser_scans"]["unknown_frame"] == 0  # /tf_static placed them
    assert result.report.counts["sonar"]["unknown_frame"] == 0


@pytest.mark.parametrize(("options", "status", "error"), [
    (["--topics", "/scan", "/sonar/x*"], DflogError.exit_code,
     f"--topics '/sonar/x*' matches no topic; it has {TOPICS}"),
    (["--exclude", "/odom"], DflogError.exit_code,
     f"--exclude '/odom' matches no topic; it has {TOPICS}"),
    (["--start", "130"], DflogError.exit_code,
     f"--start 130 (130.000 s) is after the last message; {SPAN}"),
    (["--end", "2023-06-01T00:00:00Z"], DflogError.exit_code,
     f"--end 2023-06-01T00:00:00Z (-18608400.000 s) is not after the first message; {SPAN}"),
    (["--start", "20", "--end", "10"], DflogError.exit_code,
     f"--start 20 is not before --end 10 (20.000 s >= 10.000 s); {SPAN}"),
    (["--topics", "/scan", "--start", "44", "--end", "50"], DflogError.exit_code,
     "the cut keeps no message: no message of /scan is logged in 44.000..50.000 s from the "
     "recording's start (start included, end excluded)"),
])
def test_each_bad_selection_is_one_line_and_leaves_no_file(
        tmp_path: Path, capsys: pytest.CaptureFixture, options: list[str], status: int,
        error: str) -> None:
    out = tmp_path / "cut.mcap"
    assert main(["cut", str(SHIPPED), *options, "--out", str(out)]) == status
    printed = capsys.readouterr()
    assert printed.out == "" and printed.err == f"dflog cut: error: {SHIPPED}: {error}\n"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("time", ["soon", "-5", "12:30", "2024-01-02T09:00:30"])
def test_a_malformed_time_is_one_line_and_leaves_no_file(
        tmp_path: Path, capsys: pytest.CaptureFixture, time: str) -> None:
    assert main(["cut", str(SHIPPED), "--start", time, "--out", str(tmp_path / "c.mcap")]) == 2
    printed = capsys.readouterr()
    assert printed.out == "" and printed.err == (
        f"dflog cut: error: --start {time!r}: expected SECONDS from the start of the input "
        "(12.5), @UNIX_SECONDS (@1704186012.5) or an ISO-8601 time with its zone "
        "(2024-01-02T09:00:12.5Z)\n")
    assert list(tmp_path.iterdir()) == []


def test_an_earlier_output_stays_as_it_was_unless_a_cut_replaces_it(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "cut.mcap"
    out.write_bytes(b"earlier")
    assert main(["cut", str(SHIPPED), "--out", str(out)]) == DflogError.exit_code
    assert capsys.readouterr().err == (f"dflog cut: error: {out}: the output exists; pass "
                                       "--force to replace it\n")
    assert main(["cut", str(SHIPPED), "--start", "200", "--out", str(out), "--force"]) == 2
    assert out.read_bytes() == b"earlier" and sorted(tmp_path.iterdir()) == [out]
    assert main(["cut", str(SHIPPED), "--end", "5", "--out", str(out), "--force"]) == 0
    assert open_recording(out).channels["/scan"].message_count > 0


def test_the_source_is_never_the_output(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    copy = tmp_path / "env1.mcap"
    copy.write_bytes(SHIPPED.read_bytes())
    assert main(["cut", str(copy), "--end", "5", "--out", str(copy), "--force"]) == 2
    assert capsys.readouterr().err == (f"dflog cut: error: {copy}: the output must be a new "
                                       "file, not the recording it cuts\n")
    assert copy.read_bytes() == SHIPPED.read_bytes()


def test_a_corrupt_source_is_refused_before_anything_is_written(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(SHIPPED.read_bytes()[:-100])
    out = tmp_path / "cut.mcap"
    assert main(["cut", str(broken), "--out", str(out)]) == RecordingError.exit_code
    assert capsys.readouterr().err.startswith(f"dflog cut: error: {broken}: truncated recording")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.mcap"]
