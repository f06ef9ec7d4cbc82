"""Hokuyo SCIP 2.0 wire codec (URG-04LX, UBG-04LX-F01): pure functions of bytes, shared by the
laser driver and its emulator.

Wire format (Hokuyo C-42-03320B): a request is a command line ending in LF; the reply is the echo
of that line, a status line, data lines, and an empty line. Every line but the echo carries a
checksum character, ``(sum of the line's bytes & 0x3F) + 0x30``; ``KEY:value;s`` lines sum only
``KEY:value``. Numbers are 6-bit groups + 0x30, most significant first (2 chars for GS/MS
ranges, 3 for GD/MD ranges, 4 for timestamps); data blocks are cut into lines of 64 characters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dflog.errors import DeviceError

TERMINATOR = b"\n\n"
DATA_LINE_CHARS = 64
TIMESTAMP_CHARS = 4
TIMESTAMP_BITS = 24
PP_KEYS = ("MODL", "DMIN", "DMAX", "ARES", "AMIN", "AMAX", "AFRT", "SCAN")
ERROR_CODE_LIMIT = 20  # ranges below this are error codes, never distances
NO_OBJECT_CODE = 0  # "possibly no object within range": +inf per REP 117; other codes NaN


class ScipFormatError(ValueError):
    """A line or reply that does not follow SCIP 2.0 (the message says which and why)."""


class ScipChecksumError(ScipFormatError):
    """A line whose checksum character does not match its bytes."""


# --- codec: lines and numbers -------------------------------------------------------------------

def checksum(payload: bytes) -> int:
    """The SCIP checksum character of ``payload``: (sum & 0x3F) + 0x30."""
    return (sum(payload) & 0x3F) + 0x30


def seal(payload: bytes) -> bytes:
    """``payload`` followed by its checksum character."""
    return payload + bytes((checksum(payload),))


def unseal(line: bytes, what: str) -> bytes:
    """The payload of a checksummed line; :class:`ScipChecksumError` if the sum does not match."""
    if len(line) < 2:
        raise ScipFormatError(f"{what}: line {line!r} is too short to hold a checksum")
    payload, found = line[:-1], line[-1]
    expected = checksum(payload)
    if found != expected:
        raise ScipChecksumError(
            f"{what}: checksum {chr(found)!r} in {line[:24]!r}, expected {chr(expected)!r}")
    return payload


def encode_value(value: int, width: int) -> bytes:
    """``value`` as ``width`` 6-bit characters (``encode_value(1234, 2) == b"CB"``)."""
    if not 0 <= value < 1 << (6 * width):
        raise ValueError(f"{value} does not fit in {width} SCIP characters")
    return bytes(((value >> (6 * k)) & 0x3F) + 0x30 for k in range(width - 1, -1, -1))


def decode_value(chars: bytes) -> int:
    """The number that ``chars`` encode (``decode_value(b"m2@0") == 16_000_000``)."""
    value = 0
    for char in chars:
        digit = char - 0x30
        if not 0 <= digit < 64:
            raise ScipFormatError(f"byte {char:#04x} in {chars!r} is not a SCIP character")
        value = (value << 6) | digit
    return value


def encode_values(values: np.ndarray, width: int) -> bytes:
    """Many numbers, ``width`` characters each, as one character block (vectorised)."""
    values = np.asarray(values, dtype=np.int64)
    shifts = 6 * np.arange(width - 1, -1, -1)
    digits = ((values[:, None] >> shifts) & 0x3F) + 0x30
    return digits.astype(np.uint8).tobytes()


def decode_values(chars: bytes, width: int) -> np.ndarray:
    """The numbers of a character block, ``width`` characters each (vectorised)."""
    if len(chars) % width:
        raise ScipFormatError(f"{len(chars)} data characters are not a multiple of {width}")
    digits = np.frombuffer(chars, dtype=np.uint8).astype(np.int64) - 0x30
    if digits.size and (digits.min() < 0 or digits.max() > 63):
        raise ScipFormatError("data block holds bytes outside the SCIP character range")
    digits = digits.reshape(-1, width)
    shifts = 6 * np.arange(width - 1, -1, -1)
    return (digits << shifts).sum(axis=1)


def seal_data(chars: bytes) -> list[bytes]:
    """A data block cut into lines of 64 characters, each with its checksum."""
    return [seal(chars[i:i + DATA_LINE_CHARS]) for i in range(0, len(chars), DATA_LINE_CHARS)]


def unseal_data(lines: list[bytes] | tuple[bytes, ...], what: str) -> bytes:
    """The data block of checksummed lines (every line checked)."""
    return b"".join(unseal(line, f"{what} data line {i + 1}") for i, line in enumerate(lines))


def info_line(key: str, value: str) -> bytes:
    """A ``KEY:value;s`` line of a VV/PP/II reply (the ``;`` is not summed)."""
    payload = f"{key}:{value}".encode("ascii")
    return payload + b";" + bytes((checksum(payload),))


def parse_info(lines: list[bytes] | tuple[bytes, ...], what: str) -> dict[str, str]:
    """The ``KEY:value`` pairs of a VV/PP/II reply, every line's checksum checked."""
    pairs: dict[str, str] = {}
    for number, line in enumerate(lines, start=1):
        where = f"{what} line {number}"
        if len(line) < 3 or line[-2:-1] != b";":
            raise ScipFormatError(f"{where}: {line!r} is not KEY:value;checksum")
        payload = line[:-2]
        if line[-1] != checksum(payload):
            raise ScipChecksumError(
                f"{where}: checksum {chr(line[-1])!r} in {line!r}, "
                f"expected {chr(checksum(payload))!r}")
        key, colon, value = payload.decode("ascii", "replace").partition(":")
        if not colon:
            raise ScipFormatError(f"{where}: {line!r} has no ':' between key and value")
        pairs[key] = value
    return pairs


# --- codec: replies ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Reply:
    """One reply: the echo of the request, its status code and the lines after the status."""

    echo: bytes
    status: bytes  # "00", "99", "0E"... (SCIP 1.1 style one-character codes kept as they are)
    lines: tuple[bytes, ...]

    @property
    def is_scip2(self) -> bool:
        return len(self.status) == 2


def parse_reply(block: bytes) -> Reply:
    """A reply block (without its closing empty line); the status checksum is checked."""
    lines = block.split(b"\n")
    if len(lines) < 2:
        raise ScipFormatError(f"reply {block[:24]!r} has no status line")
    echo, status = lines[0], lines[1]
    if len(status) == 3:
        code = unseal(status, f"status of {echo[:16]!r}")
    elif len(status) == 1:
        code = status  # SCIP 1.1 answers, and the "0" of a successful SCIP2.0 switch
    else:
        raise ScipFormatError(f"status line {status!r} of {echo[:16]!r} is not a status code")
    return Reply(echo, code, tuple(lines[2:]))


def encode_reply(echo: bytes, status: bytes, lines: list[bytes] | tuple[bytes, ...] = ()) -> bytes:
    """The bytes of a reply: echo, status (sealed when it has two characters), lines, empty line."""
    status_line = seal(status) if len(status) == 2 else status
    return b"\n".join((echo, status_line, *lines)) + TERMINATOR


def find_reply(block: bytes, echo_prefix: bytes) -> int:
    """Offset of the last reply in ``block`` whose echo starts with ``echo_prefix``, or -1.

    The echo is searched anywhere, not only at a line start: a reply cut mid-line runs straight
    into the next echo, and that next reply must survive.
    """
    start = block.rfind(echo_prefix)
    while start >= 0:
        try:
            parse_reply(block[start:])
            return start
        except ScipFormatError:
            start = block.rfind(echo_prefix, 0, start)
    return -1


@dataclass(frozen=True)
class ScanRequest:
    """A GD/GS (one scan) or MD/MS (stream) request: steps, cluster count, interval, count."""

    command: str  # "GD", "GS", "MD" or "MS"
    first_step: int
    last_step: int
    cluster: int = 1
    interval: int = 0  # MD/MS: scans skipped between two sent
    count: int = 0  # MD/MS: number of scans, 0 = unlimited

    @property
    def width(self) -> int:
        """Characters per range: 3 for GD/MD, 2 for GS/MS."""
        return 3 if self.command[1] == "D" else 2

    @property
    def streaming(self) -> bool:
        return self.command[0] == "M"

    @property
    def n_values(self) -> int:
        return math.ceil((self.last_step - self.first_step + 1) / self.cluster)

    def line(self, remaining: int | None = None) -> bytes:
        """The request line (without LF); for MD/MS replies, with the remaining scan count."""
        text = f"{self.command}{self.first_step:04d}{self.last_step:04d}{self.cluster:02d}"
        if self.streaming:
            count = self.count if remaining is None else remaining
            text += f"{self.interval:01d}{count:02d}"
        return text.encode("ascii")

    @property
    def echo_prefix(self) -> bytes:
        """What every echo of this request starts with (MD/MS echoes change the count)."""
        return self.line()[:-2] if self.streaming else self.line()

    @classmethod
    def parse(cls, line: bytes) -> ScanRequest:
        """A request line, e.g. ``b"MD0044072501000"`` (a ``;tag`` suffix is ignored)."""
        text = line.split(b";")[0].decode("ascii", "replace")
        command = text[:2]
        try:
            if command in ("GD", "GS") and len(text) == 12:
                return cls(command, int(text[2:6]), int(text[6:10]), int(text[10:12]))
            if command in ("MD", "MS") and len(text) == 15:
                return cls(command, int(text[2:6]), int(text[6:10]), int(text[10:12]),
                           int(text[12]), int(text[13:15]))
        except ValueError:
            pass
        raise ScipFormatError(f"{line!r} is not a GD/GS/MD/MS request")


def encode_scan(request: ScanRequest, status: bytes, timestamp_ms: int, ranges: np.ndarray,
                remaining: int | None = None) -> bytes:
    """A scan reply: echo, status, sealed timestamp, sealed data lines, empty line."""
    lines = [seal(encode_value(timestamp_ms % (1 << TIMESTAMP_BITS), TIMESTAMP_CHARS))]
    lines += seal_data(encode_values(ranges, request.width))
    return encode_reply(request.line(remaining), status, lines)


def decode_scan(reply: Reply, request: ScanRequest) -> tuple[int, np.ndarray]:
    """(24-bit device timestamp in ms, ranges in mm or error codes) of a scan reply."""
    what = f"scan {reply.echo[:15]!r}"
    if not reply.lines:
        raise ScipFormatError(f"{what}: no timestamp line")
    timestamp = decode_value(unseal(reply.lines[0], f"{what} timestamp"))
    chars = unseal_data(reply.lines[1:], what)
    expected = request.n_values * request.width
    if len(chars) != expected:
        raise ScipFormatError(f"{what}: {len(chars)} data characters, expected {expected}")
    return timestamp, decode_values(chars, request.width)


def ranges_to_metres(values: np.ndarray) -> np.ndarray:
    """Device ranges (mm) as float32 metres; error codes as +inf (code 0) or NaN (REP 117)."""
    metres = np.asarray(values, dtype=np.float32) / np.float32(1000.0)
    codes = values < ERROR_CODE_LIMIT
    metres[codes] = np.where(values[codes] == NO_OBJECT_CODE, np.inf, np.nan)
    return metres


class ReplyFramer:
    """Cuts the byte stream into reply blocks at empty lines, bounding what damage can pile up."""

    def __init__(self, limit: int = 1 << 16) -> None:
        self._buffer = bytearray()
        self._limit = limit
        self.discarded = 0  # bytes thrown away because no reply ended within the limit

    def feed(self, data: bytes) -> None:
        self._buffer += data
        if len(self._buffer) > self._limit and self._buffer.find(TERMINATOR) < 0:
            keep = self._limit // 4  # a reply may be starting at the tail
            self.discarded += len(self._buffer) - keep
            del self._buffer[:-keep]

    def next_block(self) -> bytes | None:
        """The next complete block (without the empty line), or None."""
        end = self._buffer.find(TERMINATOR)
        if end < 0:
            return None
        block = bytes(self._buffer[:end])
        del self._buffer[:end + len(TERMINATOR)]
        return block

    def clear(self) -> None:
        self._buffer.clear()


@dataclass(frozen=True)
class DeviceParameters:
    """What the PP reply says about the device: distances, steps, scan rate."""

    model: str
    min_mm: int
    max_mm: int
    steps_per_turn: int
    first_step: int
    last_step: int
    front_step: int
    rpm: int

    @classmethod
    def from_pp(cls, pp: dict[str, str], port: str) -> DeviceParameters:
        missing = [key for key in PP_KEYS if key not in pp]
        if missing:
            raise DeviceError(f"laser on {port}: the PP reply lacks {', '.join(missing)} "
                              f"(expected all of {', '.join(PP_KEYS)})")
        try:
            numbers = {key: int(pp[key]) for key in PP_KEYS[1:]}
        except ValueError as error:
            raise DeviceError(f"laser on {port}: PP holds a non-integer value ({error})") from None
        return cls(pp["MODL"], numbers["DMIN"], numbers["DMAX"], numbers["ARES"],
                   numbers["AMIN"], numbers["AMAX"], numbers["AFRT"], numbers["SCAN"])

    @property
    def scan_time(self) -> float:
        return 60.0 / self.rpm

    @property
    def time_increment(self) -> float:
        return self.scan_time / self.steps_per_turn

    def angle(self, step: float) -> float:
        """Angle of a step, counter-clockwise from the front: (step - AFRT) 2 pi / ARES."""
        return (step - self.front_step) * 2.0 * math.pi / self.steps_per_turn


@dataclass
class LaserIdentity:
    """The device's VV, PP and II replies, kept for the session metadata."""

    vv: dict[str, str] = field(default_factory=dict)
    pp: dict[str, str] = field(default_factory=dict)
    ii: dict[str, str] = field(default_factory=dict)

    def metadata(self, prefix: str) -> dict[str, str]:
        return {f"{prefix}.{group}.{key}": value
                for group, pairs in (("vv", self.vv), ("pp", self.pp), ("ii", self.ii))
                for key, value in pairs.items()}
