"""CDR codec for the recording's message types, byte-identical with ``mcap_ros2``.

Plain little-endian CDR as ROS 2 writes it: a 4-byte encapsulation header ``00 01 00 00``, then
the fields in definition order, each padded to its own size (1, 2, 4 or 8 bytes) counted from
the end of the header; strings are a uint32 length that includes a NUL terminator, the UTF-8
bytes and the NUL; sequences are a uint32 count followed by the elements. ``builtin_interfaces/
Time`` is ``int32 sec`` + ``uint32 nanosec``; messages carry one integer ``stamp_ns`` instead.

``decode_scans`` is the bulk path for many LaserScans of one layout (same frame, parameters and
beam count): all ranges come out of one ``np.frombuffer`` over the concatenated messages.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dflog.errors import DflogError, RecordingError
from dflog.recording.messages import (
    LaserScan,
    Log,
    Message,
    OccupancyGrid,
    PoseStamped,
    Range,
    TFMessage,
    TransformStamped,
)
from dflog.recording.schemas import short_type

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, no options
_HEADER_SIZE = len(ENCAPSULATION)
_NS_PER_S = 1_000_000_000

_TIME = struct.Struct("<iI")
_UINT8 = struct.Struct("<B")
_UINT32 = struct.Struct("<I")
_RANGE_FIELDS = struct.Struct("<ffff")
_SCAN_FIELDS = struct.Struct("<fffffff")
_FLOAT64_7 = struct.Struct("<ddddddd")
_MAP_INFO = struct.Struct("<fII")


class _Encoder:
    """Appends CDR fields, padding each to its alignment (counted after the header)."""

    __slots__ = ("parts", "size")

    def __init__(self) -> None:
        self.parts: list[bytes] = [ENCAPSULATION]
        self.size = 0

    def pack(self, layout: struct.Struct, alignment: int, *values: object) -> None:
        padding = -self.size % alignment
        if padding:
            self.parts.append(b"\0" * padding)
        self.parts.append(layout.pack(*values))
        self.size += padding + layout.size

    def time(self, stamp_ns: int) -> None:
        self.pack(_TIME, 4, *divmod(int(stamp_ns), _NS_PER_S))

    def string(self, text: str) -> None:
        data = text.encode("utf-8")
        self.pack(_UINT32, 4, len(data) + 1)
        self.parts += (data, b"\0")
        self.size += len(data) + 1

    def sequence(self, values: np.ndarray, alignment: int) -> None:
        self.pack(_UINT32, 4, values.size)
        padding = -self.size % alignment if values.size else 0
        if padding:
            self.parts.append(b"\0" * padding)
        data = values.tobytes()
        self.parts.append(data)
        self.size += padding + len(data)

    def result(self) -> bytes:
        return b"".join(self.parts)


def _vector(values: object, dtype: str, what: str) -> np.ndarray:
    array = np.asarray(values, dtype=dtype)
    if array.ndim != 1:
        raise DflogError(f"{what} must be one-dimensional, got shape {array.shape}")
    return array


def _encode_range(out: _Encoder, msg: Range) -> None:
    out.time(msg.stamp_ns)
    out.string(msg.frame_id)
    out.pack(_UINT8, 1, msg.radiation_type)
    out.pack(_RANGE_FIELDS, 4, msg.field_of_view, msg.min_range, msg.max_range, msg.range)


def _encode_scan(out: _Encoder, msg: LaserScan) -> None:
    out.time(msg.stamp_ns)
    out.string(msg.frame_id)
    out.pack(_SCAN_FIELDS, 4, msg.angle_min, msg.angle_max, msg.angle_increment,
             msg.time_increment, msg.scan_time, msg.range_min, msg.range_max)
    out.sequence(_vector(msg.ranges, "<f4", "LaserScan.ranges"), 4)
    out.sequence(_vector(msg.intensities, "<f4", "LaserScan.intensities"), 4)


def _encode_pose(out: _Encoder, msg: PoseStamped) -> None:
    out.time(msg.stamp_ns)
    out.string(msg.frame_id)
    out.pack(_FLOAT64_7, 8, msg.x, msg.y, msg.z, msg.qx, msg.qy, msg.qz, msg.qw)


def _encode_transform(out: _Encoder, tf: TransformStamped) -> None:
    out.time(tf.stamp_ns)
    out.string(tf.frame_id)
    out.string(tf.child_frame_id)
    out.pack(_FLOAT64_7, 8, tf.x, tf.y, tf.z, tf.qx, tf.qy, tf.qz, tf.qw)


def _encode_tf(out: _Encoder, msg: TFMessage) -> None:
    out.pack(_UINT32, 4, len(msg.transforms))
    for transform in msg.transforms:
        _encode_transform(out, transform)


def _encode_grid(out: _Encoder, msg: OccupancyGrid) -> None:
    data = _vector(msg.data, "i1", "OccupancyGrid.data")
    if data.size != msg.width * msg.height:
        raise DflogError(f"OccupancyGrid.data has {data.size} cells, expected width * height = "
                         f"{msg.width} * {msg.height}")
    out.time(msg.stamp_ns)
    out.string(msg.frame_id)
    out.time(msg.map_load_time_ns)
    out.pack(_MAP_INFO, 4, msg.resolution, msg.width, msg.height)
    out.pack(_FLOAT64_7, 8, msg.origin_x, msg.origin_y, msg.origin_z,
             msg.origin_qx, msg.origin_qy, msg.origin_qz, msg.origin_qw)
    out.sequence(data, 1)


def _encode_log(out: _Encoder, msg: Log) -> None:
    out.time(msg.stamp_ns)
    out.pack(_UINT8, 1, msg.level)
    out.string(msg.name)
    out.string(msg.msg)
    out.string(msg.file)
    out.string(msg.function)
    out.pack(_UINT32, 4, msg.line)


_ENCODERS: dict[type, Callable[[_Encoder, object], None]] = {
    Range: _encode_range,
    LaserScan: _encode_scan,
    PoseStamped: _encode_pose,
    TFMessage: _encode_tf,
    OccupancyGrid: _encode_grid,
    Log: _encode_log,
}


def encode(msg: Message) -> bytes:
    """CDR bytes of a message, identical to ``mcap_ros2``'s serializer for ``SCHEMAS[msg.TYPE]``."""
    encoder = _ENCODERS.get(type(msg))
    if encoder is None:
        raise DflogError(f"cannot encode {type(msg).__name__}: expected one of "
                         f"{', '.join(cls.__name__ for cls in _ENCODERS)}")
    out = _Encoder()
    try:
        encoder(out, msg)
    except (struct.error, OverflowError, TypeError, ValueError) as error:
        raise DflogError(f"cannot encode {msg.TYPE}: {error}") from error
    return out.result()


class _Decoder:
    """Reads CDR fields from ``data``, skipping each field's alignment padding."""

    __slots__ = ("data", "pos")

    def __init__(self, data: bytes | memoryview) -> None:
        self.data = data
        self.pos = _HEADER_SIZE

    def unpack(self, layout: struct.Struct, alignment: int) -> tuple:
        self.pos += -(self.pos - _HEADER_SIZE) % alignment
        values = layout.unpack_from(self.data, self.pos)
        self.pos += layout.size
        return values

    def time(self) -> int:
        sec, nanosec = self.unpack(_TIME, 4)
        return sec * _NS_PER_S + nanosec

    def string(self) -> str:
        (length,) = self.unpack(_UINT32, 4)
        end = self.pos + length
        if end > len(self.data):
            raise ValueError(f"a string of {length} bytes runs past the end")
        # Writers differ on whether "" is length 0 or 1 (a lone NUL).
        text = str(self.data[self.pos:end - 1], "utf-8") if length > 1 else ""
        self.pos = end
        return text

    def sequence(self, dtype: str, alignment: int) -> np.ndarray:
        (count,) = self.unpack(_UINT32, 4)
        if count:
            self.pos += -(self.pos - _HEADER_SIZE) % alignment
        values = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.pos).copy()
        self.pos += values.nbytes
        return values


def _decode_range(src: _Decoder) -> Range:
    stamp_ns = src.time()
    frame_id = src.string()
    (radiation_type,) = src.unpack(_UINT8, 1)
    fov, min_range, max_range, distance = src.unpack(_RANGE_FIELDS, 4)
    return Range(stamp_ns, frame_id, radiation_type, fov, min_range, max_range, distance)


def _decode_scan(src: _Decoder) -> LaserScan:
    stamp_ns = src.time()
    frame_id = src.string()
    fields = src.unpack(_SCAN_FIELDS, 4)
    ranges = src.sequence("<f4", 4)
    intensities = src.sequence("<f4", 4)
    return LaserScan(stamp_ns, frame_id, *fields, ranges=ranges, intensities=intensities)


def _decode_pose(src: _Decoder) -> PoseStamped:
    stamp_ns = src.time()
    frame_id = src.string()
    return PoseStamped(stamp_ns, frame_id, *src.unpack(_FLOAT64_7, 8))


def _decode_tf(src: _Decoder) -> TFMessage:
    (count,) = src.unpack(_UINT32, 4)
    transforms = []
    for _ in range(count):
        stamp_ns = src.time()
        frame_id = src.string()
        child_frame_id = src.string()
        transforms.append(TransformStamped(stamp_ns, frame_id, child_frame_id,
                                           *src.unpack(_FLOAT64_7, 8)))
    return TFMessage(transforms)


def _decode_grid(src: _Decoder) -> OccupancyGrid:
    stamp_ns = src.time()
    frame_id = src.string()
    map_load_time_ns = src.time()
    resolution, width, height = src.unpack(_MAP_INFO, 4)
    origin = src.unpack(_FLOAT64_7, 8)
    data = src.sequence("i1", 1)
    return OccupancyGrid(stamp_ns, frame_id, map_load_time_ns, resolution, width, height,
                         *origin, data=data)


def _decode_log(src: _Decoder) -> Log:
    stamp_ns = src.time()
    (level,) = src.unpack(_UINT8, 1)
    name, msg, file, function = src.string(), src.string(), src.string(), src.string()
    (line,) = src.unpack(_UINT32, 4)
    return Log(stamp_ns, level, name, msg, file, function, line)


_DECODERS: dict[str, Callable[[_Decoder], Message]] = {
    Range.TYPE: _decode_range,
    LaserScan.TYPE: _decode_scan,
    PoseStamped.TYPE: _decode_pose,
    TFMessage.TYPE: _decode_tf,
    OccupancyGrid.TYPE: _decode_grid,
    Log.TYPE: _decode_log,
}
_DECODERS.update({short_type(name): fn for name, fn in list(_DECODERS.items())})


def can_decode(schema_name: str) -> bool:
    """Whether ``decode`` knows the type ``schema_name``."""
    return schema_name in _DECODERS


def decode(schema_name: str, data: bytes | memoryview) -> Message:
    """The message that CDR ``data`` of type ``schema_name`` holds (inverse of ``encode``)."""
    decoder = _DECODERS.get(schema_name)
    if decoder is None:
        raise RecordingError(f"cannot decode type {schema_name!r}: expected one of "
                             f"{', '.join(sorted(n for n in _DECODERS if '/msg/' in n))}")
    if bytes(data[:2]) != ENCAPSULATION[:2]:
        raise RecordingError(f"{schema_name}: CDR encapsulation {bytes(data[:4]).hex(' ')}, "
                             f"expected {ENCAPSULATION.hex(' ')} (little-endian plain CDR)")
    src = _Decoder(data)
    try:
        return decoder(src)
    except (struct.error, ValueError) as error:  # UnicodeDecodeError is a ValueError
        raise RecordingError(f"{schema_name}: malformed CDR at byte {src.pos} of {len(data)}: "
                             f"{error}") from error


def header_frame_id(schema_name: str, data: bytes | memoryview) -> str:
    """The ``header.frame_id`` of a message whose first field is a std_msgs/Header (Range,
    LaserScan, PoseStamped, ...), read without decoding the rest."""
    if bytes(data[:2]) != ENCAPSULATION[:2]:
        raise RecordingError(f"{schema_name}: CDR encapsulation {bytes(data[:4]).hex(' ')}, "
                             f"expected {ENCAPSULATION.hex(' ')} (little-endian plain CDR)")
    src = _Decoder(data)
    try:
        src.time()
        return src.string()
    except (struct.error, ValueError) as error:
        raise RecordingError(f"{schema_name}: malformed CDR header at byte {src.pos} of "
                             f"{len(data)}: {error}") from error


@dataclass(frozen=True)
class ScanParameters:
    """What LaserScans of one layout share besides their beam count: the frame and the scan's
    angles (rad), timing (s) and range limits (m)."""

    frame_id: str
    angle_min: float
    angle_increment: float
    time_increment: float
    scan_time: float
    range_min: float
    range_max: float

    def parameters(self) -> ScanParameters:
        """These parameters alone (of a layout or a batch of scans)."""
        return ScanParameters(self.frame_id, self.angle_min, self.angle_increment,
                              self.time_increment, self.scan_time, self.range_min,
                              self.range_max)


@dataclass(frozen=True, kw_only=True)
class ScanLayout(ScanParameters):
    """Where the ranges sit in LaserScans that share frame, scan parameters and beam count.

    ``signature`` is bytes 12 to ``ranges_offset`` (frame id, the seven scan parameters and the
    beam count); a message fits the layout when it is ``size`` bytes long, is little-endian CDR
    and carries the same signature.
    """

    size: int
    signature: bytes
    ranges_offset: int
    beams: int

    @classmethod
    def of(cls, data: bytes | memoryview) -> ScanLayout:
        """The layout of one LaserScan message (DflogError if it is not a valid one)."""
        scan = decode(LaserScan.TYPE, data)  # validates the whole message
        src = _Decoder(data)
        src.time()
        src.string()
        src.unpack(_SCAN_FIELDS, 4)
        src.unpack(_UINT32, 4)
        ranges_offset = src.pos
        return cls(size=len(data), signature=bytes(data[12:ranges_offset]),
                   ranges_offset=ranges_offset, beams=scan.ranges.size, frame_id=scan.frame_id,
                   angle_min=scan.angle_min, angle_increment=scan.angle_increment,
                   time_increment=scan.time_increment, scan_time=scan.scan_time,
                   range_min=scan.range_min, range_max=scan.range_max)


def _fitting_rows(messages: Sequence[bytes | memoryview], size: int, signature: bytes,
                  signature_end: int) -> np.ndarray | None:
    """The messages as rows of a uint8 [N, size] array when every one is ``size`` bytes of
    little-endian CDR with ``signature`` at bytes 12 to ``signature_end``; else None."""
    if any(len(message) != size for message in messages):
        return None
    rows = np.frombuffer(b"".join(messages), dtype=np.uint8).reshape(len(messages), size)
    if not ((rows[:, :2] == np.frombuffer(ENCAPSULATION[:2], np.uint8)).all()
            and (rows[:, 12:signature_end] == np.frombuffer(signature, np.uint8)).all()):
        return None
    return rows


def _header_stamps(rows: np.ndarray) -> np.ndarray:
    """int64 [N] ns of the header stamps (sec int32, nanosec uint32 at byte 4) of ``rows``."""
    stamps = rows[:, 4:12].copy()
    return stamps.view("<i4")[:, 0] * np.int64(_NS_PER_S) + stamps.view("<u4")[:, 1]


def decode_scans(messages: Sequence[bytes | memoryview],
                 layout: ScanLayout) -> tuple[np.ndarray, np.ndarray] | None:
    """(stamp_ns int64[N], ranges float32[N, B]) of LaserScans that all fit ``layout``.

    None when any message does not fit; the caller then takes ``ScanLayout.of`` each message.
    """
    rows = _fitting_rows(messages, layout.size, layout.signature, layout.ranges_offset)
    if rows is None:
        return None
    end = layout.ranges_offset + 4 * layout.beams
    return _header_stamps(rows), rows[:, layout.ranges_offset:end].copy().view("<f4")


# The fixed fields that end a PoseStamped (position, orientation) and a Range (field of view,
# min and max range, range): their dtype, count and CDR alignment.
FIXED_TAILS = {PoseStamped.TYPE: ("<f8", 7, 8), Range.TYPE: ("<f4", 4, 4)}


@dataclass(frozen=True)
class FixedLayout:
    """Where the fixed fields sit in PoseStamped or Range messages that share their frame id
    (and, for a Range, its radiation type): ``size`` bytes, ``signature`` = bytes 12 to
    ``fields_offset``, then ``count`` values of ``dtype``."""

    size: int
    signature: bytes
    fields_offset: int
    dtype: str
    count: int
    frame_id: str

    @classmethod
    def of(cls, schema_name: str, data: bytes | memoryview) -> FixedLayout:
        """The layout of one message of ``schema_name`` (RecordingError if it is not valid)."""
        message = decode(schema_name, data)  # validates the whole message
        dtype, count, alignment = FIXED_TAILS[schema_name]
        src = _Decoder(data)
        src.time()
        src.string()
        if schema_name == Range.TYPE:
            src.unpack(_UINT8, 1)
        src.pos += -(src.pos - _HEADER_SIZE) % alignment
        return cls(len(data), bytes(data[12:src.pos]), src.pos, dtype, count, message.frame_id)


def decode_fixed(messages: Sequence[bytes | memoryview],
                 layout: FixedLayout) -> tuple[np.ndarray, np.ndarray] | None:
    """(stamp_ns int64[N], fields [N, count]) of messages that all fit ``layout``: a
    PoseStamped's x, y, z, qx, qy, qz, qw (float64), a Range's field of view, min range, max
    range and range (float32). None when any message does not fit."""
    rows = _fitting_rows(messages, layout.size, layout.signature, layout.fields_offset)
    if rows is None:
        return None
    end = layout.fields_offset + np.dtype(layout.dtype).itemsize * layout.count
    return _header_stamps(rows), rows[:, layout.fields_offset:end].copy().view(layout.dtype)
