"""An emulated Hokuyo UBG-04LX-F01 speaking SCIP 2.0 on a pseudo-terminal.

Commands: SCIP2.0, VV, PP, II, BM, QT, RS, GD/GS, MD/MS, TM0/TM1/TM2. The device can power up in
SCIP 1.1 (every command but SCIP2.0 answers ``E``), stuck in time-adjust mode (everything but TM
answers ``0E``) or still streaming MD from an earlier session. Scans are latched at step 0
(timestamp from the 24-bit millisecond timer) and sent when the last requested step has been
measured, as the real device does.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

import numpy as np

from dflog.errors import ConfigError
from dflog.world.rig import LaserSpec
from recorders.drivers.clock import host_time_ns
from recorders.emulators.device import DeviceTimer, EmulatedDevice
from recorders.emulators.pty import PtyPort
from recorders.protocols.scip2 import (
    TIMESTAMP_BITS,
    TIMESTAMP_CHARS,
    ScanRequest,
    ScipFormatError,
    encode_reply,
    encode_scan,
    encode_value,
    info_line,
    seal,
)

START_MODES = ("scip2", "scip1.1", "time_adjust", "streaming")


class Scip2Emulator(EmulatedDevice):
    """``measure(world_time_s)`` gives the mm values of steps ``spec.first_step..last_step``.

    At ``rate_scale`` > 1 the world is measured at most once per real scan period and the latest
    measurement is repeated in between, so the emulator keeps pace with the faster stream.
    """

    name = "laser"

    def __init__(self, port: PtyPort, spec: LaserSpec, measure: Callable[[float], np.ndarray], *,
                 start_mode: str = "scip2", clock_start_ms: int = 0,
                 clock_drift_ppm: float = 0.0, serial_number: str = "EMU00001",
                 **options) -> None:
        if start_mode not in START_MODES:
            raise ConfigError(f"laser start_mode {start_mode!r}: expected one of "
                              f"{', '.join(START_MODES)}")
        super().__init__(port, **options)
        self.spec = spec
        self.measure = measure
        self.start_mode = start_mode
        self.serial_number = serial_number
        self.timer = DeviceTimer(clock_start_ms, clock_drift_ppm)
        self.rpm = round(60.0 / spec.scan_period)
        self.period = 60.0 / self.rpm
        self.latched: deque[tuple[int, int]] = deque(maxlen=4096)  # (device ms, host ns)
        self._input = bytearray()
        self._sends: deque[tuple[float, bytes]] = deque()
        self._latest: tuple[float, np.ndarray] | None = None

    # -- state

    def power_up(self) -> None:
        self.mode = "scip2" if self.start_mode == "streaming" else self.start_mode
        self.laser_on = False
        self._stream: ScanRequest | None = None
        self._remaining = 0
        self._input.clear()
        self._sends.clear()
        self.timer.reset(self.timer.start_ms)
        if self.start_mode == "streaming":
            self._start_stream(ScanRequest("MD", self.spec.first_step, self.spec.last_step),
                               now=None)

    def _start_stream(self, request: ScanRequest, now: float | None) -> None:
        self.laser_on = True
        self._stream = request
        self._remaining = request.count
        self._next_latch = time.monotonic() if now is None else now

    # -- commands

    def receive(self, data: bytes, now: float) -> None:
        self._input += data
        while (end := self._input.find(b"\n")) >= 0:
            line = bytes(self._input[:end]).rstrip(b"\r")
            del self._input[:end + 1]
            if line:
                self._command(line, now)

    def _command(self, line: bytes, now: float) -> None:
        if self.mode == "scip1.1":
            if line == b"SCIP2.0":
                self.mode = "scip2"
                self.reply(encode_reply(line, b"0"))
            else:
                self.reply(encode_reply(line, b"E"))
            return
        name = line[:2]
        if self.mode == "time_adjust":
            if line == b"TM1":
                self.reply(encode_reply(line, b"00", [self._time_line()]))
            elif line == b"TM2":
                self.mode = "scip2"
                self.reply(encode_reply(line, b"00"))
            elif line == b"TM0":
                self.reply(encode_reply(line, b"02"))  # already adjusting
            else:
                self.reply(encode_reply(line, b"0E"))
            return
        if line in (b"VV", b"PP", b"II"):
            self.reply(encode_reply(line, b"00", self._info(line.decode())))
        elif line == b"BM":
            self.reply(encode_reply(line, b"02" if self.laser_on else b"00"))
            self.laser_on = True
        elif line in (b"QT", b"RS"):
            self._stream = None
            self._sends.clear()
            self.laser_on = False
            if line == b"RS":
                self.timer.reset(0)
            self.reply(encode_reply(line, b"00"))
        elif line == b"TM0":
            self.mode = "time_adjust"
            self.reply(encode_reply(line, b"00"))
        elif line in (b"TM1", b"TM2"):
            self.reply(encode_reply(line, b"01"))  # not in time-adjust mode
        elif name in (b"GD", b"GS", b"MD", b"MS"):
            self._scan_command(line, now)
        else:
            self.reply(encode_reply(line, b"0E"))  # SCIP2.0 included: already in SCIP 2.0

    def _scan_command(self, line: bytes, now: float) -> None:
        try:
            request = ScanRequest.parse(line)
        except ScipFormatError:
            self.reply(encode_reply(line, b"01"))
            return
        spec = self.spec
        if not (spec.first_step <= request.first_step <= request.last_step <= spec.last_step
                and request.cluster >= 1):
            self.reply(encode_reply(line, b"01"))
            return
        if request.streaming:
            self.reply(encode_reply(line, b"00"))
            self._start_stream(request, now)
        elif not self.laser_on:
            self.reply(encode_reply(line, b"10"))
        else:
            device_ms, values = self._scan(request, now)
            self.reply(encode_scan(request, b"00", device_ms, values))

    def _time_line(self) -> bytes:
        return seal(encode_value(self.timer.ms() % (1 << TIMESTAMP_BITS), TIMESTAMP_CHARS))

    def _info(self, name: str) -> list[bytes]:
        spec = self.spec
        model = "UBG-04LX-F01"
        if name == "VV":
            pairs = [("VEND", "Hokuyo Automatic Co.,Ltd."),
                     ("PROD", f"SOKUIKI Sensor {model} (emulated)"),
                     ("FIRM", "3.3.00,09/04/14"), ("PROT", "SCIP 2.0"),
                     ("SERI", self.serial_number)]
        elif name == "PP":
            pairs = [("MODL", f"{model}(Hokuyo Automatic Co.,Ltd.)"),
                     ("DMIN", str(round(spec.min_range * 1000))),
                     ("DMAX", str(round(spec.max_range * 1000))),
                     ("ARES", str(spec.steps_per_turn)), ("AMIN", str(spec.first_step)),
                     ("AMAX", str(spec.last_step)), ("AFRT", str(spec.front_step)),
                     ("SCAN", str(self.rpm))]
        else:
            timer = encode_value(self.timer.ms() % (1 << TIMESTAMP_BITS), TIMESTAMP_CHARS)
            pairs = [("MODL", model), ("LASR", "ON" if self.laser_on else "OFF"),
                     ("SCSP", f"Initial({self.rpm}[rpm])"),
                     ("MESM", "Measuring" if self._stream else "Idle"),
                     ("SBPS", "USB only"), ("TIME", timer.decode("ascii")),
                     ("STAT", "Sensor works well.")]
        return [info_line(key, value) for key, value in pairs]

    # -- scanning

    def _scan(self, request: ScanRequest, latch: float) -> tuple[int, np.ndarray]:
        """(device ms at step 0, the requested values) of a scan latched at ``latch``."""
        if self._latest is None or latch - self._latest[0] >= self.period:
            self._latest = (latch, np.asarray(self.measure(self.world_time(latch)), np.int64))
        values = self._latest[1]
        first = request.first_step - self.spec.first_step
        values = values[first:first + request.last_step - request.first_step + 1]
        if request.cluster > 1:
            values = np.minimum.reduceat(values, np.arange(0, len(values), request.cluster))
        device_ms = self.timer.ms(latch)
        latch_ns = host_time_ns() - round((time.monotonic() - latch) * 1e9)
        self.latched.append((device_ms % (1 << TIMESTAMP_BITS), latch_ns))
        return device_ms, values

    def tick(self, now: float) -> float:
        stream = self._stream
        if stream is not None and now >= self._next_latch:
            latch = self._next_latch
            device_ms, values = self._scan(stream, latch)
            self._remaining = max(self._remaining - 1, 0)
            frame = encode_scan(stream, b"99", device_ms, values,
                                remaining=self._remaining if stream.count else 0)
            measured = self.scaled(self.period * stream.last_step / self.spec.steps_per_turn)
            self._sends.append((latch + measured, frame))
            self._next_latch = latch + self.scaled(self.period) * (stream.interval + 1)
            if now - self._next_latch > self.scaled(self.period):
                self._next_latch = now  # fell behind: skip, as a busy device drops scans
            if stream.count and self._remaining == 0:
                self._stream = None
        while self._sends and self._sends[0][0] <= now:
            self.stream(self._sends.popleft()[1], "scan")
        due = [self._sends[0][0]] if self._sends else []
        if self._stream is not None:
            due.append(self._next_latch)
        return min(due, default=now + 0.05)

    def flip_positions(self, frame: bytes) -> np.ndarray:
        """Bytes of the checksummed lines (status, timestamp, data), never the echo."""
        raw = np.frombuffer(frame, np.uint8)
        positions = np.flatnonzero(raw != 0x0A)
        return positions[positions > frame.index(b"\n")]
