"""Hokuyo SCIP 2.0: the protocol codec and the laser driver (URG-04LX, UBG-04LX-F01).

Wire format (Hokuyo C-42-03320B): a request is a command line ending in LF; the reply is the echo
of that line, a status line, data lines, and an empty line. Every line but the echo carries a
checksum character, ``(sum of the line's bytes & 0x3F) + 0x30``; ``KEY:value;s`` lines sum only
``KEY:value``. Numbers are 6-bit groups + 0x30, most significant first (2 chars for GS/MS
ranges, 3 for GD/MD ranges, 4 for timestamps); data blocks are cut into lines of 64 characters.

The codec half of the module is pure functions of bytes (the emulator encodes with it); the
driver half brings a device up the way mature drivers do, streams MD scans, checks every
checksum, resynchronises on the next echo line after damage, maps the device clock onto the host
clock and reconnects after an unplug.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import serial

from dflog.errors import DflogError
from dflog.recording.messages import INFO, WARN, LaserScan
from dflog.world.rig import LaserSpec
from recorders.drivers.clock import DeviceClock, Unwrapper, host_time_ns, median_offset_ns
from recorders.drivers.serialport import (
    Backoff,
    PortReader,
    Watchdog,
    bring_up_or_close,
    open_port,
)
from recorders.drivers.sink import Sink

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


# --- driver --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LaserGeometry:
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
    def from_pp(cls, pp: dict[str, str], port: str) -> LaserGeometry:
        missing = [key for key in PP_KEYS if key not in pp]
        if missing:
            raise DflogError(f"laser on {port}: the PP reply lacks {', '.join(missing)} "
                             f"(expected all of {', '.join(PP_KEYS)})")
        try:
            numbers = {key: int(pp[key]) for key in PP_KEYS[1:]}
        except ValueError as error:
            raise DflogError(f"laser on {port}: PP holds a non-integer value ({error})") from None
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


class _StreamLost(Exception):
    """The device stopped streaming on its own (status 21-49 and the like)."""


class ScipNoReply(DflogError):
    """The device did not answer a command in time."""


class Scip2Laser:
    """A SCIP 2.0 laser on a serial port, streaming MD scans as LaserScan messages.

    ``connect()`` brings the device up (DflogError when the port or the device is wrong);
    ``run(stop)`` streams until ``stop`` is set, turning every fault into an event and
    reconnecting with backoff after an unplug.
    """

    def __init__(self, spec: LaserSpec, sink: Sink, port: str, *, baudrate: int = 115200,
                 sync_samples: int = 10, reply_timeout: float = 1.0) -> None:
        self.spec = spec
        self.sink = sink
        self.port = port
        self.baudrate = baudrate
        self.sync_samples = sync_samples
        self.reply_timeout = reply_timeout
        self.source = spec.name
        self.identity = LaserIdentity()
        self.geometry: LaserGeometry | None = None
        self.clock: DeviceClock | None = None
        self._request = ScanRequest("MD", spec.first_step, spec.last_step)
        self._reader: PortReader | None = None
        self._framer = ReplyFramer()
        self._stamps = Unwrapper(TIMESTAMP_BITS)
        self.scans = 0

    # -- connection and bring-up

    def connect(self) -> dict[str, str]:
        """Open the port and bring the device up; DflogError naming the port when it fails.

        Returns the VV/PP/II replies as session metadata (``laser.pp.ARES`` ...)."""
        self._reader = PortReader(open_port(self.port, self.baudrate, f"laser {self.source}"))
        bring_up_or_close(f"laser {self.source}", self.port, self._bring_up, self.close)
        return {"laser.port": self.port, **self.identity.metadata("laser")}

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def _bring_up(self) -> None:
        self._framer.clear()
        self._enter_scip2()
        vv = self._info("VV")
        pp = self._info("PP")
        ii = self._info("II")
        self.identity = LaserIdentity(vv, pp, ii)
        self.geometry = LaserGeometry.from_pp(pp, self.port)
        self._check_rig(self.geometry)
        self._stamps = Unwrapper(TIMESTAMP_BITS)
        self.clock = DeviceClock(self._synchronise_clock())
        laser_on = self.command(b"BM")
        if laser_on.status not in (b"00", b"02"):
            raise DflogError(f"laser {self.source} on {self.port}: BM (laser on) answered status "
                             f"{laser_on.status.decode(errors='replace')} (01 = laser fault)")
        self._start_stream()

    def _enter_scip2(self) -> None:
        """QT and drain; SCIP2.0 on a SCIP 1.1 or unknown answer; TM2 when stuck in time-adjust."""
        switched = adjusted = False
        while True:
            reply = self._drain_for(b"QT")
            if reply is not None and reply.status == b"00":
                return
            if reply is not None and reply.status == b"0E" and not adjusted:
                self.command(b"TM2")
                adjusted = True
                self.sink.event(self.source, "bring-up", "left time-adjust mode (TM2)", INFO)
            elif (reply is None or not reply.is_scip2) and not switched:
                self._drain_for(b"SCIP2.0")
                switched = True
                self.sink.event(self.source, "bring-up", "sent SCIP2.0: the device did not "
                                "answer QT in SCIP 2.0", INFO)
            else:
                answer = (f"last answer {(reply.echo + b' ' + reply.status)!r}" if reply
                          else "no answer")
                raise DflogError(f"laser {self.source} on {self.port}: no SCIP 2.0 device "
                                 f"answered QT ({answer}; expected a Hokuyo URG)")

    def _drain_for(self, request: bytes) -> Reply | None:
        """Send ``request`` and read (and drop) whatever streams until its reply, or None."""
        self._write(request)
        deadline = time.monotonic() + self.reply_timeout
        while time.monotonic() < deadline:
            block = self._next_block(deadline)
            if block is None:
                return None
            start = find_reply(block, request)
            if start >= 0:
                return parse_reply(block[start:])
        return None

    def command(self, request: bytes) -> Reply:
        """Send one command and return its reply (other replies in between are dropped)."""
        reply = self._drain_for(request)
        if reply is None:
            raise ScipNoReply(f"laser {self.source} on {self.port}: no reply to "
                              f"{request.decode(errors='replace')} within {self.reply_timeout} s")
        return reply

    def _info(self, name: str) -> dict[str, str]:
        reply = self.command(name.encode())
        if reply.status != b"00":
            raise DflogError(f"laser {self.source} on {self.port}: {name} answered status "
                             f"{reply.status.decode(errors='replace')}, expected 00")
        try:
            return parse_info(reply.lines, f"{name} reply")
        except ScipFormatError as error:
            raise DflogError(f"laser {self.source} on {self.port}: {error}") from None

    def _check_rig(self, geometry: LaserGeometry) -> None:
        spec = self.spec
        for key, rig_value, device_value, pp_key in (
                ("steps_per_turn", spec.steps_per_turn, geometry.steps_per_turn, "ARES"),
                ("front_step", spec.front_step, geometry.front_step, "AFRT")):
            if rig_value != device_value:
                raise DflogError(f"rig laser.{key} = {rig_value} but the laser on {self.port} "
                                 f"reports {pp_key} = {device_value}")
        if spec.first_step < geometry.first_step or spec.last_step > geometry.last_step:
            raise DflogError(
                f"rig laser steps {spec.first_step}..{spec.last_step} lie outside the laser's "
                f"measured steps {geometry.first_step}..{geometry.last_step} (PP AMIN/AMAX) "
                f"on {self.port}")

    def _synchronise_clock(self) -> int:
        """TM0; TM1 repeated, offset = host midpoint - device time, median; TM2."""
        reply = self.command(b"TM0")
        if reply.status not in (b"00", b"02"):
            raise DflogError(f"laser {self.source} on {self.port}: TM0 answered status "
                             f"{reply.status.decode(errors='replace')}")
        samples: list[tuple[int, int, int]] = []
        for _ in range(self.sync_samples):
            before = host_time_ns()
            reply = self.command(b"TM1")
            after = host_time_ns()
            if reply.status != b"00" or not reply.lines:
                continue
            try:
                device_ms = decode_value(unseal(reply.lines[0], "TM1 time"))
            except ScipFormatError as error:
                self.sink.event(self.source, "checksum", str(error))
                continue
            samples.append((before, self._stamps.unwrap(device_ms) * 1_000_000, after))
        self.command(b"TM2")
        if not samples:
            raise DflogError(f"laser {self.source} on {self.port}: no valid TM1 time reply")
        return median_offset_ns(samples)

    def _start_stream(self) -> None:
        reply = self.command(self._request.line())
        if reply.status != b"00":
            raise DflogError(f"laser {self.source} on {self.port}: "
                             f"{self._request.line().decode()} answered status "
                             f"{reply.status.decode(errors='replace')}, expected 00")

    # -- reading

    def _write(self, request: bytes) -> None:
        assert self._reader is not None
        self._reader.write(request + b"\n")

    def _next_block(self, deadline: float) -> bytes | None:
        assert self._reader is not None
        while True:
            block = self._framer.next_block()
            if block is not None:
                return block
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._framer.feed(self._reader.read())

    def grab_scan(self) -> LaserScan | None:
        """One GD scan (for a quick device check while not streaming)."""
        request = ScanRequest("GD", self.spec.first_step, self.spec.last_step)
        self.command(b"QT")
        self.command(b"BM")
        reply = self.command(request.line())
        if reply.status != b"00":
            return None
        return self._to_message(reply, request, host_time_ns())

    def _to_message(self, reply: Reply, request: ScanRequest, arrival_ns: int) -> LaserScan:
        assert self.geometry is not None and self.clock is not None
        timestamp_ms, values = decode_scan(reply, request)
        device_ns = self._stamps.unwrap(timestamp_ms) * 1_000_000
        jump = self.clock.observe(device_ns, arrival_ns)
        if jump is not None:
            self.sink.event(self.source, "clock", f"device clock jumped by {jump / 1e6:+.1f} ms; "
                            "mapping re-anchored on arrival times")
        geometry = self.geometry
        # the timestamp is latched at step 0; the scan's stamp is its first requested step
        first_offset = request.first_step * geometry.time_increment
        stamp_ns = self.clock.to_host(device_ns) + round(first_offset * 1e9)
        increment = request.cluster * 2.0 * math.pi / geometry.steps_per_turn
        angle_min = geometry.angle(request.first_step)
        return LaserScan(
            stamp_ns=stamp_ns, frame_id=self.spec.frame_id, angle_min=angle_min,
            angle_max=angle_min + (request.n_values - 1) * increment,
            angle_increment=increment, time_increment=geometry.time_increment * request.cluster,
            scan_time=geometry.scan_time, range_min=geometry.min_mm / 1000.0,
            range_max=geometry.max_mm / 1000.0, ranges=ranges_to_metres(values))

    def _handle_block(self, block: bytes, arrival_ns: int) -> None:
        start = find_reply(block, self._request.echo_prefix)
        if start < 0:
            self.sink.event(self.source, "resync", f"skipped {len(block) + 2} bytes without an "
                            f"echo line: {block[:32]!r}")
            return
        if start > 0:
            self.sink.event(self.source, "resync",
                            f"skipped {start} bytes before the next echo line")
        reply = parse_reply(block[start:])
        if reply.status == b"00":
            return  # the acknowledgement of MD
        if reply.status != b"99":
            self._report_status(reply.status)
            return
        try:
            message = self._to_message(reply, self._request, arrival_ns)
        except ScipChecksumError as error:
            self.sink.event(self.source, "checksum", f"scan dropped: {error}")
            return
        except ScipFormatError as error:
            self.sink.event(self.source, "resync", f"scan dropped: {error}")
            return
        self.scans += 1
        self.sink.publish(self.spec.topic, message, arrival_ns)

    def _report_status(self, status: bytes) -> None:
        code = status.decode(errors="replace")
        if code == "98":
            self.sink.event(self.source, "device", "status 98: resumed after trouble", INFO)
        elif code.isdigit() and 50 <= int(code) <= 97:
            self.sink.event(self.source, "device", f"status {code}: hardware trouble")
        else:
            self.sink.event(self.source, "device", f"status {code}: streaming stopped")
            raise _StreamLost(f"status {code}")

    def _stream(self, stop: threading.Event) -> None:
        """Read scans until ``stop``; raises on a lost port, restarts MD after a stall."""
        assert self.geometry is not None and self._reader is not None
        watchdog = Watchdog(max(1.0, 10.0 * self.geometry.scan_time))
        while (data := self._reader.read_until(stop)) is not None:
            arrival_ns = host_time_ns()
            self._framer.feed(data)
            before = self.scans
            while (block := self._framer.next_block()) is not None:
                self._handle_block(block, arrival_ns)
            watchdog.heard(data, self.scans != before)
            if self._framer.discarded:
                self.sink.event(self.source, "resync",
                                f"discarded {self._framer.discarded} bytes without a reply end")
                self._framer.discarded = 0
            if (stalled := watchdog.stalled()) is not None:
                self.sink.event(self.source, "stall", f"{stalled}: restarting the stream")
                self._framer.clear()
                self._enter_scip2()
                self._start_stream()
                watchdog.reset()

    def run(self, stop: threading.Event) -> None:
        """Stream until ``stop`` is set; unplugs become a gap and events, never a crash."""
        backoff = Backoff()
        while not stop.is_set():
            if self._reader is None:
                try:
                    self._reader = PortReader(open_port(self.port, self.baudrate,
                                                        f"laser {self.source}"))
                    self._bring_up()
                except (DflogError, serial.SerialException, OSError) as error:
                    self.close()
                    if backoff.attempts == 0:
                        self.sink.event(self.source, "waiting",
                                        f"{error}; retrying with backoff", INFO)
                    stop.wait(backoff.next_delay())
                    continue
                self.sink.event(self.source, "reconnect",
                                f"reconnected to {self.port} after {backoff.elapsed():.1f} s")
                backoff.reset()
            try:
                self._stream(stop)
            except (serial.SerialException, OSError, _StreamLost, DflogError) as error:
                self.sink.event(self.source, "disconnect", f"lost {self.port}: {error}", WARN)
                self.close()
                backoff.start()
        self._quit()

    def _quit(self) -> None:
        """Stop streaming and turn the laser off before closing (best effort)."""
        if self._reader is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self._write(b"QT")
            self.close()
