"""Fuzzing: random cuts and byte flips of a recording through the reader, `dflog info`,
`dflog recover` and `dflog import ros2`, random bytes through the CARMEN, SCIP 2.0 and
line-protocol (sonar multiplexer, odometry board, MaxSonar EZ1) parsers, and random rows of
numbers (NaN, inf, huge and tiny among them) through `dflog import table`, and any value at
any key of a study spec or a map_server YAML (the declared inputs of `dflog study` and `dflog
score`), any selection (`--start`, `--end`, `--topics`, `--exclude`) through `dflog cut` and
`dflog import table`, and any name through `dflog rigs --toml`. Every outcome is a
clean refusal (the documented error) or the right values; never another exception, never a
hang (every input is finite and nothing here waits on anything).

The example counts are small so the suite stays well under a minute; ``scripts/fuzz.py`` runs
the same properties for as long as asked (``DFLOG_FUZZ_EXAMPLES``, ``DFLOG_FUZZ_SEED``).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st
from support.format import canonical, write_sample

from dflog.app.cli import main
from dflog.errors import DflogError
from dflog.recording.reader import open_recording
from dflog.recording.recover import recover
from dflog.recording.writer import RecordingWriter
from recorders.importers.carmen import import_carmen, parse_carmen
from recorders.importers.rosbag import import_rosbag
from recorders.protocols import lineproto, scip2

EXAMPLES = int(os.environ.get("DFLOG_FUZZ_EXAMPLES", "25"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow,
                                       HealthCheck.function_scoped_fixture])


def reseeded(test):
    """The test with ``DFLOG_FUZZ_SEED`` as hypothesis' seed when the soak script sets it."""
    value = os.environ.get("DFLOG_FUZZ_SEED")
    return seed(int(value))(test) if value else test


# --- the recordings -------------------------------------------------------------------------

class Sample:
    """A recording and what reading it gives: messages, metadata, attachments."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.data = path.read_bytes()
        rec = open_recording(path)
        self.messages = contents(rec)
        self.metadata, self.attachments = rec.metadata, rec.attachments
        with open(path, "rb") as file:
            from mcap.reader import SeekingReader

            summary = SeekingReader(file).get_summary()
        # the bytes of the chunks and their message indexes: the only bytes a file without a
        # data section CRC protects (metadata and attachments are not covered there)
        self.chunk_bytes = [(c.chunk_start_offset,
                             c.chunk_start_offset + c.chunk_length + c.message_index_length)
                            for c in summary.chunk_indexes]


def contents(rec) -> list[tuple[str, int, object]]:
    return [(topic, log_time, canonical(message)) for topic, log_time, message in rec.messages()]


@pytest.fixture(scope="module")
def samples(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Sample]:
    folder = tmp_path_factory.mktemp("fuzz")
    written = folder / "written.mcap"
    write_sample(written)
    # the same without its data section CRC (as files of older writers): every chunk is checked
    legacy = folder / "legacy.mcap"
    data = bytearray(written.read_bytes())
    summary_start = int.from_bytes(data[-8 - 20:-8 - 12], "little")
    data[summary_start - 4:summary_start] = bytes(4)  # DataEnd's CRC: 0 = not computed
    legacy.write_bytes(bytes(data))
    # a live recording: a zstd block per record, so cut chunks are salvaged message by message
    live = folder / "live.mcap"
    rec = open_recording(written)
    with RecordingWriter(live, session=rec.session, record_blocks=True) as writer:
        for topic, log_time, message in rec.messages():
            writer.write(topic, message, log_time)
    return {name: Sample(path) for name, path in
            (("written", written), ("legacy", legacy), ("live", live))}


@st.composite
def damage(draw, sample: Sample, chunks_only: bool = False) -> tuple:
    """Where to cut the sample, ``("cut", byte)``, or which bytes to change and how,
    ``("flip", ((byte, xor mask), ...))`` (small to print when an example fails)."""
    if draw(st.booleans()):
        return "cut", draw(st.integers(0, len(sample.data) - 1))
    flips = []
    for _ in range(draw(st.integers(1, 3))):
        if chunks_only:
            start, end = draw(st.sampled_from(sample.chunk_bytes))
            at = draw(st.integers(start, end - 1))
        else:
            at = draw(st.integers(0, len(sample.data) - 1))
        flips.append((at, draw(st.integers(1, 255))))
    return "flip", tuple(flips)


def damaged(sample: Sample, how: tuple) -> bytes:
    kind, where = how
    if kind == "cut":
        return sample.data[:where]
    data = bytearray(sample.data)
    for at, mask in where:
        data[at] ^= mask
    return bytes(data)


def fresh(folder: Path, name: str, data: bytes) -> Path:
    path = folder / name
    path.write_bytes(data)
    for old in folder.glob("out*"):
        old.unlink()
    return path


# --- the recording through the reader, info, recover and import ros2 ------------------------

@pytest.mark.parametrize("kind", ["written", "legacy"])
@FUZZ
@given(data=st.data())
@reseeded
def test_a_damaged_recording_reads_right_or_is_refused(samples, kind, tmp_path, data):
    sample = samples[kind]
    spoiled = damaged(sample, data.draw(damage(sample, chunks_only=kind == "legacy")))
    path = fresh(tmp_path, "spoiled.mcap", spoiled)
    try:
        rec = open_recording(path)
        got = (contents(rec), rec.metadata, rec.attachments)
        rec.scans(), rec.sonar(), rec.poses(), rec.events(), rec.transforms()
    except DflogError:
        return
    assert got == (sample.messages, sample.metadata, sample.attachments)


@FUZZ
@given(data=st.data())
@reseeded
def test_info_on_a_damaged_recording_reports_or_refuses(samples, tmp_path, data):
    sample = samples["written"]
    spoiled = damaged(sample, data.draw(damage(sample)))
    path = fresh(tmp_path, "spoiled.mcap", spoiled)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(["info", str(path), "--json"])
    assert status in (0, 4), err.getvalue()  # 4: a RecordingError
    if status == 0 and spoiled != sample.data:
        summary = json.loads(out.getvalue())
        assert summary["problems"], "a damaged recording with no problem reported"
    if status == 4:
        assert len(err.getvalue().strip().splitlines()) == 1


@pytest.mark.parametrize("kind", ["written", "live"])
@FUZZ
@given(data=st.data())
@reseeded
def test_recover_keeps_only_true_messages(samples, kind, tmp_path, data):
    sample = samples[kind]
    how = data.draw(damage(sample, chunks_only=True))
    spoiled = damaged(sample, how)
    path = fresh(tmp_path, "spoiled.mcap", spoiled)
    out = tmp_path / "out.mcap"
    try:
        report = recover(path, out)
    except DflogError:
        return
    report.lines()
    kept = contents(open_recording(out))
    assert not Counter(map(repr, kept)) - Counter(map(repr, sample.messages)), \
        "recover kept a message the recording does not hold"
    assert report.messages == len(kept)
    if how[0] == "cut":  # the messages before the cut, in file order per channel
        for topic in {t for t, _, _ in kept}:
            mine = [m for m in kept if m[0] == topic]
            assert mine == [m for m in sample.messages if m[0] == topic][:len(mine)]


@FUZZ
@given(data=st.data())
@reseeded
def test_import_ros2_of_a_damaged_recording_is_right_or_refused(samples, tmp_path, data):
    sample = samples["written"]
    spoiled = damaged(sample, data.draw(damage(sample, chunks_only=True)))
    path = fresh(tmp_path, "spoiled.mcap", spoiled)
    try:
        import_rosbag(path, tmp_path / "out.mcap")
    except DflogError:
        return
    imported = [(t, lt, m) for t, lt, m in contents(open_recording(tmp_path / "out.mcap"))]
    expected = samples.setdefault("imported", None)
    if expected is None:
        import_rosbag(sample.path, tmp_path / "original.mcap", force=True)
        samples["imported"] = expected = contents(open_recording(tmp_path / "original.mcap"))
    assert imported == expected


# --- parsers ----------------------------------------------------------------------------------

CARMEN_WORDS = ["FLASER", "RLASER", "ROBOTLASER1", "ODOM", "TRUEPOS", "SONAR", "PARAM", "NEFF",
                "#", "robot_frontlaser_offset", "host", "nohost"]
NUMBERS = st.one_of(st.integers(-10**12, 10**12).map(str),
                    st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.sampled_from(["nan", "inf", "-inf", "1e400", "-0", "0x10", "", "3.5.6"]))
CARMEN_LINE = st.lists(st.one_of(st.sampled_from(CARMEN_WORDS), NUMBERS,
                                 st.text(max_size=6)), max_size=40).map(" ".join)
VALID_LINES = [
    "ODOM 0.0 0.0 0.0 0.5 0 0 9.0 host 9.0",
    "FLASER 4 1.0 2.0 50.0 0.0 0.5 0.0 0.0 0.5 0.0 0.0 10.0 host 10.0",
    "ODOM 0.5 0.0 0.0 0.5 0 0 10.0 host 10.0",
    "SONAR 15 2 1.0 2.0 0.1 0.0 0.0 -0.1 0.0 3.14 10.5 host 10.5",
]


@FUZZ
@given(lines=st.lists(st.one_of(CARMEN_LINE, st.sampled_from(VALID_LINES)), max_size=30))
@reseeded
def test_carmen_lines_parse_or_are_counted_as_malformed(lines, tmp_path):
    log = parse_carmen(lines, "fuzz.log")
    assert sum(log.summary.read.values()) + sum(log.summary.skipped.values()) <= len(lines)
    path = tmp_path / "fuzz.log"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", errors="replace")
    out = tmp_path / "out.mcap"
    out.unlink(missing_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy RuntimeWarning counts as a failure too
        try:
            import_carmen(path, out)
        except DflogError:
            return
    rec = open_recording(out)
    poses = rec.poses()
    assert np.isfinite(poses[["x", "y", "theta"]].to_numpy()).all()
    for topic, info in rec.channels.items():
        times = rec.log_times(topic)
        assert (np.diff(times) >= 0).all(), topic
        assert info.message_count == len(times)


def scip_request() -> st.SearchStrategy[scip2.ScanRequest]:
    return st.builds(lambda command, first, span, cluster: scip2.ScanRequest(
        command, first, first + span, cluster),
        st.sampled_from(["GD", "GS", "MD", "MS"]), st.integers(0, 700), st.integers(0, 80),
        st.integers(1, 9))


@FUZZ
@given(request=scip_request(), stamp=st.integers(0, (1 << 24) - 1), data=st.data())
@reseeded
def test_scip2_scans_round_trip_and_damage_is_refused_or_harmless(request, stamp, data):
    limit = (1 << (6 * request.width)) - 1
    ranges = np.array(data.draw(st.lists(st.integers(0, limit), min_size=request.n_values,
                                         max_size=request.n_values)), np.int64)
    wire = scip2.encode_scan(request, b"99", stamp, ranges)
    framer = scip2.ReplyFramer()
    framer.feed(wire)
    got = scip2.decode_scan(scip2.parse_reply(framer.next_block()), request)
    assert got[0] == stamp and got[1].tolist() == ranges.tolist()
    spoiled = bytearray(wire)
    for _ in range(data.draw(st.integers(1, 4))):
        spoiled[data.draw(st.integers(0, len(wire) - 1))] = data.draw(st.integers(0, 255))
    framer = scip2.ReplyFramer(limit=256)
    framer.feed(bytes(spoiled) + data.draw(st.binary(max_size=64)))
    while (block := framer.next_block()) is not None:
        try:
            reply = scip2.parse_reply(block)
            decoded = scip2.decode_scan(reply, request)
        except scip2.ScipFormatError:
            continue
        # SCIP's 6-bit checksum misses a flip of a value character's top bits: such a value
        # can only differ where the line was damaged; anything else decodes as sent
        assert decoded[1].shape == ranges.shape


@FUZZ
@given(noise=st.binary(max_size=400))
@reseeded
def test_scip2_random_bytes_are_refused_cleanly(noise):
    framer = scip2.ReplyFramer(limit=128)
    framer.feed(noise)
    request = scip2.ScanRequest("MD", 44, 725, 1)
    for block in [*iter(framer.next_block, None), noise]:
        for parse in (lambda b: scip2.decode_scan(scip2.parse_reply(b), request),
                      scip2.parse_reply, scip2.ScanRequest.parse,
                      lambda b: scip2.parse_info(b.split(b"\n"), "fuzz"),
                      lambda b: scip2.unseal_data(b.split(b"\n"), "fuzz"),
                      lambda b: scip2.find_reply(b, b"MD0044")):
            with contextlib.suppress(scip2.ScipFormatError):
                parse(block)


@FUZZ
@given(fields=st.lists(st.text(st.characters(min_codepoint=33, max_codepoint=126,
                                             exclude_characters="$*,"), max_size=8),
                       min_size=1, max_size=6), data=st.data())
@reseeded
def test_line_protocol_round_trips_and_damage_is_caught(fields, data):
    wire = lineproto.encode_sentence(*fields)
    assert lineproto.decode_sentence(wire[:-2]) == fields
    at = data.draw(st.integers(1, len(wire) - 3))
    bit = 1 << data.draw(st.integers(0, 7))
    spoiled = bytearray(wire[:-2])
    spoiled[at] ^= bit
    with pytest.raises(lineproto.LineFormatError):  # XOR catches any single flipped bit
        lineproto.decode_sentence(bytes(spoiled))


@FUZZ
@given(noise=st.binary(max_size=300), chunks=st.lists(st.integers(1, 50), max_size=10))
@reseeded
def test_line_protocol_and_maxsonar_random_bytes_are_refused_cleanly(noise, chunks):
    from recorders.drivers.maxsonar import parse_reading

    framer = lineproto.LineFramer(b"\r\n", drop_first=False)
    at = 0
    for size in [*chunks, len(noise)]:
        framer.feed(noise[at:at + size])
        at += size
        while (line := framer.next_line()) is not None:
            with contextlib.suppress(lineproto.LineFormatError):
                lineproto.decode_sentence(line)
    for frame in noise.split(b"\r"):
        with contextlib.suppress(lineproto.LineFormatError):
            inches, garbage = parse_reading(frame + b"\r")
            assert 6 <= inches <= 254 and 0 <= garbage <= len(frame)


TABLE_MAPPING = ('[time]\nunit = "s"\n[sonar]\nfile = "s.txt"\ntime_column = 1\n'
                 'range_unit = "m"\nmax_range = 5.0\nbeta_deg = 15.0\n'
                 '[[sonar.channel]]\ncolumn = 2\nbearing_deg = 0\n'
                 '[pose]\ntime_column = 1\nx_column = 3\ny_column = 4\ntheta_column = 5\n'
                 'length_unit = "m"\nangle_unit = "rad"\n')


@FUZZ
@given(rows=st.lists(st.lists(NUMBERS, min_size=0, max_size=6).map(" ".join), max_size=20))
@reseeded
def test_a_text_table_imports_finite_poses_and_readings_or_is_refused(rows, tmp_path):
    (tmp_path / "s.txt").write_text("\n".join(rows) + "\n", encoding="utf-8")
    (tmp_path / "m.toml").write_text(TABLE_MAPPING, encoding="utf-8")
    from recorders.importers.table import import_table

    out = tmp_path / "out.mcap"
    out.unlink(missing_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy RuntimeWarning counts as a failure too
        try:
            summary = import_table(tmp_path / "m.toml", out)
        except DflogError:
            assert not out.exists()
            return
    rec = open_recording(out)
    if "/pose" in rec.channels:  # no pose row may be readable at all: noted, not refused
        assert np.isfinite(rec.poses()[["x", "y", "theta"]].to_numpy()).all()
    ranges = rec.sonar()["range_m"].to_numpy()
    # a reading is a range, a no-echo (+inf) or invalid (NaN: zero or below in the file)
    assert ranges.size and ((ranges > 0) | np.isnan(ranges)).all()
    assert summary.written["/sonar/s1"] == ranges.size


# --- the declared inputs of study and score -----------------------------------------------------

TOML_VALUE = st.recursive(
    st.one_of(st.booleans(), st.integers(-10**12, 10**12), st.floats(allow_nan=True),
              st.text(max_size=12)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12)
SPEC = {"study": {"name": "t", "metrics": ["boundary_f_k1", "f1"]},
        "configuration": [{"name": "df", "fusion": "bayes-trust"},
                          {"name": "ct", "grid": "conventional"}],
        "recordings": {"rooms": ["env1"], "seeds": [1, 2], "generated_rooms": 2},
        "evaluation": {"clamp": [0.02, 0.98], "margins": {"f1": 0.01},
                       "sweep": {"walls": ["drawn", "faces"]}},
        "pair": [{"a": "df", "b": "ct", "primary": True}]}
SPEC_PLACES = [("study", "metrics"), ("study", "resamples"), ("configuration", 0, "fusion"),
               ("configuration", 1, "conventional"), ("recordings", "seeds"),
               ("recordings", "generated_rooms"), ("recordings", "generated_seeds"),
               ("evaluation", "clamp"), ("evaluation", "walls"), ("evaluation", "margins"),
               ("evaluation", "alpha"), ("evaluation", "sweep"), ("pair", 0, "primary"),
               ("pair", 0, "a"), ("base",), ("evaluation",)]


@FUZZ
@reseeded
@given(place=st.sampled_from(SPEC_PLACES), value=TOML_VALUE)
def test_a_study_spec_with_any_value_anywhere_is_read_or_refused_by_name(place, value):
    import copy

    from analysis.study_spec import parse_spec

    spec = copy.deepcopy(SPEC)
    target = spec
    for step in place[:-1]:
        target = target[step]
    target[place[-1]] = value
    try:
        parse_spec(spec, "spec.toml")
    except DflogError as error:
        assert str(error).startswith("spec.toml: ") and "\n" not in str(error)


MAP_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")


@FUZZ
@reseeded
@given(values=st.fixed_dictionaries({}, optional={key: TOML_VALUE for key in MAP_KEYS}),
       pixels=st.binary(max_size=64))
def test_a_map_server_yaml_with_any_values_is_read_or_refused_by_name(values, pixels, tmp_path):
    import yaml

    from analysis.score import read_maps

    (tmp_path / "m.pgm").write_bytes(b"P5\n3 2\n255\n" + pixels[:6].ljust(6, b"\0"))
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(values, allow_unicode=True))
    try:
        maps = read_maps(str(tmp_path / "m.yaml"))
    except DflogError as error:
        assert "\n" not in str(error)
    else:
        for found in maps:
            prob = found.grid.prob
            assert np.all((prob >= 0) & (prob <= 1) | np.isnan(prob))


# --- the selection options of cut and the importers, and the built-in rigs -------------------

TIME_TEXT = st.one_of(NUMBERS, st.sampled_from(["@0", "@1704186012.5", "2024-01-02T09:00:05Z",
                                                "2024-01-02T09:00:05", "-1", "1e9", "@nan"]),
                      st.text(max_size=8))
TOPIC_TEXT = st.one_of(st.sampled_from(["/scan", "/pose", "/sonar/*", "/tf*", "/nothing", "*",
                                        "[", "/pose/truth"]), st.text(max_size=6))
SELECTION = st.fixed_dictionaries({}, optional={
    "--start": TIME_TEXT, "--end": TIME_TEXT,
    "--topics": st.lists(TOPIC_TEXT, min_size=1, max_size=3),
    "--exclude": st.lists(TOPIC_TEXT, min_size=1, max_size=3)})


def selection_argv(options: dict) -> list[str]:
    """The options as words, each value joined to its option (a value may start with '-')."""
    words = []
    for option, value in options.items():
        values = value if isinstance(value, list) else [value]
        words += [f"{option}={values[0]}", *([option, *values[1:]] if values[1:] else [])]
    return [w for w in words if "\0" not in w]


def run_quietly(argv: list[str]) -> tuple[int, str]:
    """``dflog argv`` in this process: its status (argparse's refusal too) and stderr."""
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        try:
            status = main(argv)
        except SystemExit as stop:
            status = int(stop.code or 0)
    return status, err.getvalue()


@pytest.mark.parametrize("command", ["cut", "import table"])
@FUZZ
@given(options=SELECTION)
@reseeded
def test_any_selection_cuts_or_imports_or_is_refused_in_one_line(samples, command, options,
                                                                 tmp_path):
    from recorders.importers.table import import_table  # noqa: F401 - loaded before the clock

    out = tmp_path / "out.mcap"
    out.unlink(missing_ok=True)
    source = (str(samples["written"].path) if command == "cut" else
              str(Path(__file__).resolve().parents[1] / "recorders" / "importers" / "examples"
                  / "pioneer8" / "mapping.toml"))
    status, err = run_quietly([*command.split(), source, "--out", str(out),
                               *selection_argv(options)])
    if status == 0:
        rec = open_recording(out)  # a whole recording, every message inside the selection
        assert sum(info.message_count for info in rec.channels.values()) > 0
    else:
        assert status == 2 and "Traceback" not in err, err
        assert err.splitlines()[-1].startswith(f"dflog {command.split()[0]}: error: "), err
        assert not out.exists() and not list(tmp_path.glob(".out.mcap*"))


@FUZZ
@given(name=st.one_of(st.sampled_from(["pioneer-3dx", "peoplebot", "pioneer", ""]),
                      st.text(max_size=12)))
@reseeded
def test_rigs_prints_a_built_in_rig_or_refuses_the_name_in_one_line(name):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(["rigs", f"--toml={name}"])
    if status == 0:
        from dflog.world.rig import parse_rig

        assert parse_rig(out.getvalue(), name).name
    else:
        assert status in (2, 3) and len(err.getvalue().splitlines()) == 1, err.getvalue()
