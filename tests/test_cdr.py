"""The CDR codec against mcap_ros2 (the oracle), byte for byte, in both directions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from support.format import (
    canonical,
    from_ros,
    oracle_decoder,
    oracle_encoder,
    scan,
    to_ros,
)

from dflog.errors import DflogError, RecordingError
from dflog.recording import cdr
from dflog.recording.messages import (
    LaserScan,
    Log,
    OccupancyGrid,
    PoseStamped,
    Range,
    TFMessage,
    TransformStamped,
)
from dflog.recording.transforms import pose_transform

# int32 seconds of builtin_interfaces/Time, as whole nanoseconds
stamps = st.integers(min_value=-(2**31) * 10**9, max_value=(2**31 - 1) * 10**9 + 999_999_999)
# odd and even lengths shift every later field's alignment; unicode exercises UTF-8 lengths
texts = st.text(alphabet=st.characters(codec="utf-8"), max_size=9)
special32 = st.sampled_from([np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0])
float32s = st.one_of(st.floats(width=32, allow_nan=False), special32)
float64s = st.one_of(st.floats(allow_nan=False), st.sampled_from([np.nan, np.inf, -np.inf]))
float32_arrays = hnp.arrays(np.float32, st.integers(0, 40), elements=float32s)

ranges = st.builds(Range, stamps, texts, st.integers(0, 255), float32s, float32s, float32s,
                   float32s)
laser_scans = st.builds(LaserScan, stamps, texts, float32s, float32s, float32s, float32s,
                        float32s, float32s, float32s, float32_arrays, float32_arrays)
poses = st.builds(PoseStamped, stamps, texts, *[float64s] * 7)
transforms = st.builds(TransformStamped, stamps, texts, texts, *[float64s] * 7)
tf_messages = st.builds(TFMessage, st.lists(transforms, max_size=4))


@st.composite
def grids(draw: st.DrawFn) -> OccupancyGrid:
    width, height = draw(st.integers(0, 7)), draw(st.integers(0, 7))
    data = draw(hnp.arrays(np.int8, width * height))
    return OccupancyGrid(draw(stamps), draw(texts), draw(stamps), draw(float32s), width, height,
                         *[draw(float64s) for _ in range(7)], data=data)


logs = st.builds(Log, stamps, st.integers(0, 255), texts, texts, texts, texts,
                 st.integers(0, 2**32 - 1))
messages = st.one_of(ranges, laser_scans, poses, tf_messages, grids(), logs)


@settings(max_examples=300, deadline=None)
@given(messages)
def test_encode_is_byte_identical_with_mcap_ros2(msg):
    assert cdr.encode(msg) == oracle_encoder(msg.TYPE)(to_ros(msg))


@settings(max_examples=300, deadline=None)
@given(messages)
def test_decode_reads_what_mcap_ros2_wrote(msg):
    data = oracle_encoder(msg.TYPE)(to_ros(msg))
    assert canonical(cdr.decode(msg.TYPE, data)) == canonical(msg)


@settings(max_examples=300, deadline=None)
@given(messages)
def test_mcap_ros2_reads_what_encode_wrote(msg):
    decoded = oracle_decoder(msg.TYPE)(cdr.encode(msg))
    assert canonical(from_ros(msg.TYPE, decoded)) == canonical(msg)


@settings(max_examples=200, deadline=None)
@given(poses, texts)
def test_a_pose_as_tf_is_byte_identical_with_mcap_ros2(pose, base_frame):
    # /tf from /pose, against the TFMessage mcap_ros2 writes from the pose's own ROS fields
    # (header -> header, position -> translation, orientation -> rotation)
    ros = to_ros(pose)
    expected = oracle_encoder(TFMessage.TYPE)({"transforms": [{
        "header": ros["header"], "child_frame_id": base_frame,
        "transform": {"translation": ros["pose"]["position"],
                      "rotation": ros["pose"]["orientation"]}}]})
    assert cdr.encode(pose_transform(pose, base_frame)) == expected


def test_a_planar_pose_as_tf_by_hand():
    # 1.5 s, "map" -> "base_link" at (1, 2) facing +y: qz = qw = sqrt(1/2)
    data = cdr.encode(pose_transform(PoseStamped.planar(1_500_000_000, "map", 1.0, 2.0,
                                                        np.pi / 2), "base_link"))
    assert data[:24] == bytes.fromhex(
        "00010000" "01000000"             # header, one transform
        "01000000" "0065cd1d"             # sec 1, nanosec 500 000 000
        "04000000" "6d617000")            # "map" + NUL
    assert data[24:38] == bytes.fromhex("0a000000") + b"base_link\0"
    # byte 38 is 34 after the header: the float64s are padded to 40 after it (44 here)
    assert data[38:44] == bytes(6) and len(data) == 44 + 7 * 8
    assert np.frombuffer(data[44:], "<f8").tolist() == pytest.approx(
        [1.0, 2.0, 0.0, 0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])


def test_range_bytes_by_hand():
    msg = Range(1_000_000_002, "abc", 0, 0.5, 0.25, 4.0, 1.0)
    assert cdr.encode(msg) == bytes.fromhex(
        "00010000" "01000000" "02000000"  # header, sec 1, nanosec 2
        "04000000" "61626300"             # "abc" + NUL
        "00" "000000"                     # radiation_type, padding to 4
        "0000003f" "0000803e" "00008040" "0000803f")  # 0.5 0.25 4.0 1.0


def test_pose_float64_is_aligned_to_eight_after_the_header():
    # header 4 + time 8 + length 4 + "ab\0" 3 = 19 -> 15 after the header -> pad 1 to 16
    data = cdr.encode(PoseStamped(0, "ab", 1.0, 2.0))
    assert data[19:20] == b"\0" and len(data) == 20 + 7 * 8
    assert np.frombuffer(data[20:], "<f8").tolist() == [1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0]


def test_empty_string_written_as_length_zero_is_read():
    # string length 0 ends at byte 16; the float64 pose starts at 20 (16 after the header)
    data = bytes.fromhex("00010000" "05000000" "00000000" "00000000" "00000000") + bytes(7 * 8)
    assert cdr.decode(PoseStamped.TYPE, data).frame_id == ""


def test_short_type_names_decode():
    msg = Range(5, "s", 0, 0.5, 0.125, 6.0, 2.0)
    assert cdr.decode("sensor_msgs/Range", cdr.encode(msg)) == msg


def test_truncated_message_names_type_and_byte():
    data = cdr.encode(scan(7, beams=10))
    with pytest.raises(RecordingError, match=r"sensor_msgs/msg/LaserScan: malformed CDR at byte"):
        cdr.decode(LaserScan.TYPE, data[:-12])


def test_big_endian_and_unknown_types_are_refused():
    with pytest.raises(RecordingError, match="encapsulation 00 00 00 00"):
        cdr.decode(Range.TYPE, b"\0\0\0\0" + bytes(40))
    with pytest.raises(RecordingError, match="cannot decode type 'std_msgs/msg/String'"):
        cdr.decode("std_msgs/msg/String", b"\0\1\0\0")


def test_out_of_range_values_are_refused():
    with pytest.raises(DflogError, match="rcl_interfaces/msg/Log"):
        cdr.encode(Log(0, 300, "n", "m"))
    with pytest.raises(DflogError, match="width \\* height = 3 \\* 2"):
        cdr.encode(OccupancyGrid(0, "map", 0, 0.05, 3, 2, 0, 0, 0, 0, 0, 0, 1,
                                 np.zeros(5, np.int8)))


def test_decode_scans_bulk_matches_general_decode():
    scans = [scan(i * 25_000_000, seed=i) for i in range(5)]
    data = [cdr.encode(s) for s in scans]
    layout = cdr.ScanLayout.of(data[0])
    assert (layout.beams, layout.frame_id, layout.size) == (683, "laser", len(data[0]))
    stamps, ranges = cdr.decode_scans([memoryview(d) for d in data], layout)
    assert stamps.tolist() == [s.stamp_ns for s in scans]
    assert ranges.shape == (5, 683) and ranges.dtype == np.float32
    assert ranges.tobytes() == b"".join(s.ranges.tobytes() for s in scans)


def test_decode_scans_refuses_a_scan_of_another_layout():
    layout = cdr.ScanLayout.of(cdr.encode(scan(0)))
    other_frame = cdr.encode(scan(1, frame_id="lasex"))  # same size, other signature
    assert len(other_frame) == layout.size
    assert cdr.decode_scans([cdr.encode(scan(2)), other_frame], layout) is None
    assert cdr.decode_scans([cdr.encode(scan(3, beams=682))], layout) is None
