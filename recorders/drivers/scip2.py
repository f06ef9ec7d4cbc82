"""The Hokuyo SCIP 2.0 laser driver (URG-04LX, UBG-04LX-F01); the codec is
``recorders.protocols.scip2``.

It brings a device up the way mature drivers do, streams MD scans, checks every checksum,
resynchronises on the next echo line after damage, maps the device clock onto the host clock and
reconnects after an unplug.
"""


from __future__ import annotations

import contextlib
import math
import threading
import time

import serial

from dflog.errors import ConfigError, DeviceError, DflogError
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
from recorders.protocols.scip2 import (
    TIMESTAMP_BITS,
    DeviceParameters,
    LaserIdentity,
    Reply,
    ReplyFramer,
    ScanRequest,
    ScipChecksumError,
    ScipFormatError,
    decode_scan,
    decode_value,
    find_reply,
    parse_info,
    parse_reply,
    ranges_to_metres,
    unseal,
)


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
        self.geometry: DeviceParameters | None = None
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
        self.geometry = DeviceParameters.from_pp(pp, self.port)
        self._check_rig(self.geometry)
        self._stamps = Unwrapper(TIMESTAMP_BITS)
        self.clock = DeviceClock(self._synchronise_clock())
        laser_on = self.command(b"BM")
        if laser_on.status not in (b"00", b"02"):
            raise DeviceError(f"laser {self.source} on {self.port}: BM (laser on) answered status "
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
                raise DeviceError(f"laser {self.source} on {self.port}: no SCIP 2.0 device "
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
            raise DeviceError(f"laser {self.source} on {self.port}: {name} answered status "
                              f"{reply.status.decode(errors='replace')}, expected 00")
        try:
            return parse_info(reply.lines, f"{name} reply")
        except ScipFormatError as error:
            raise DeviceError(f"laser {self.source} on {self.port}: {error}") from None

    def _check_rig(self, geometry: DeviceParameters) -> None:
        spec = self.spec
        for key, rig_value, device_value, pp_key in (
                ("steps_per_turn", spec.steps_per_turn, geometry.steps_per_turn, "ARES"),
                ("front_step", spec.front_step, geometry.front_step, "AFRT")):
            if rig_value != device_value:
                raise ConfigError(f"rig laser.{key} = {rig_value} but the laser on {self.port} "
                                  f"reports {pp_key} = {device_value}")
        if spec.first_step < geometry.first_step or spec.last_step > geometry.last_step:
            raise ConfigError(
                f"rig laser steps {spec.first_step}..{spec.last_step} lie outside the laser's "
                f"measured steps {geometry.first_step}..{geometry.last_step} (PP AMIN/AMAX) "
                f"on {self.port}")

    def _synchronise_clock(self) -> int:
        """TM0; TM1 repeated, offset = host midpoint - device time, median; TM2."""
        reply = self.command(b"TM0")
        if reply.status not in (b"00", b"02"):
            raise DeviceError(f"laser {self.source} on {self.port}: TM0 answered status "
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
            raise DeviceError(f"laser {self.source} on {self.port}: no valid TM1 time reply")
        return median_offset_ns(samples)

    def _start_stream(self) -> None:
        reply = self.command(self._request.line())
        if reply.status != b"00":
            raise DeviceError(f"laser {self.source} on {self.port}: "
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
