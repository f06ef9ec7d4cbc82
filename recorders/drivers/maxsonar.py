"""The LV-MaxSonar-EZ1 ring: each sensor on its own port, or several behind a multiplexer board.

Direct wiring (``kind = "maxsonar"``): one inverted-logic USB-serial adapter per sensor, the
sensor's TX on the adapter's RXD and the adapter's TXD on the sensor's RX (docs/protocols.md).
The idle line holds RX low, so the sensor waits; sending one 0x00 byte raises RX for nine bit
times (0.94 ms at 9600 baud, well over the 20 us the EZ1 needs) and triggers one reading,
``R###<CR>`` in inches about 49 ms later. The driver fires the sensors in the rig's firing
order, ``spacing`` apart, and stamps each reading with its trigger time.

Multiplexed (``kind = "mux"``): a microcontroller strobes the RX pins itself in the order and
spacing the driver configures and sends ``$R,<channel>,<inches>,<board ms>*HH`` lines; the board
time is mapped onto the host clock.

Either way the first, possibly partial, frame after opening a port is dropped: the direct
driver drains each port before its first trigger, the multiplexer driver skips any line that
is not a whole sentence while it waits for the board's answers.
"""

from __future__ import annotations

import re
import select
import threading
import time
from dataclasses import dataclass
from typing import Any

import serial

from dflog.errors import ConfigError, DeviceError, DflogError
from dflog.recording.messages import INFO, ULTRASOUND, Range
from dflog.world.rig import Rig, SonarSpec, firing_spacing
from recorders.drivers.board import LineBoard
from recorders.drivers.clock import host_time_ns
from recorders.drivers.serialport import Backoff, PortReader, open_port
from recorders.drivers.sink import Sink
from recorders.protocols.lineproto import LineFormatError, LineFramer, encode_sentence

METRES_PER_INCH = 0.0254
MIN_INCHES, MAX_INCHES = 6, 254
RANGING_S = 0.049  # one EZ1 measurement cycle
SERIAL_S = 5 * 10 / 9600  # R###<CR> at 9600 8N1
TRIGGER = b"\x00"
DIRECT_BAUDRATE = 9600
MUX_BAUDRATE = 115200
MUX_IDENTITY = "SONARMUX"
_READING = re.compile(rb"R(\d{3})")


def range_message(spec: SonarSpec, inches: int, stamp_ns: int) -> Range:
    """A ``sensor_msgs/Range`` of one reading (metres; field of view is the full cone 2 beta)."""
    return Range(stamp_ns, spec.frame_id, ULTRASOUND, spec.field_of_view, spec.min_range,
                 spec.max_range, inches * METRES_PER_INCH)


def parse_reading(frame: bytes) -> tuple[int, int]:
    """(inches, bytes of garbage before the reading) of one CR-terminated EZ1 frame.

    The frame starts at its last ``R``: garbage or a cut frame before it costs nothing else.
    """
    start = frame.rfind(b"R")
    match = _READING.fullmatch(frame[start:]) if start >= 0 else None
    if match is None:
        raise LineFormatError(f"{frame[:16]!r} is not an R###<CR> reading")
    inches = int(match.group(1))
    if not MIN_INCHES <= inches <= MAX_INCHES:
        raise LineFormatError(f"{frame[:16]!r}: {inches} inches is outside the EZ1's 6..254")
    return inches, start


# --- wiring ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class SonarWiring:
    """How the ring is wired: ``kind`` "maxsonar" (``ports`` per sonar name) or "mux" (one
    ``port`` for all; ``channels`` board input -> sonar name)."""

    kind: str
    ports: dict[str, str]
    baudrate: int
    channels: dict[int, str]


def sonar_wiring(rig: Rig, aliases: dict[str, str] | None = None) -> SonarWiring:
    """The ring's wiring from the rig's ``[sonar.transport]`` tables; DflogError naming the key.

    ``aliases`` maps port names (e.g. ``emulator:sonar``) to device paths.
    """
    aliases = aliases or {}
    kinds: dict[str, str] = {}
    ports: dict[str, str] = {}
    channels: dict[int, str] = {}
    baudrates: set[int] = set()
    for index, spec in enumerate(rig.sonars):
        where = f"sonar[{index}].transport"
        transport: dict[str, Any] = spec.transport
        kind = transport.get("kind")
        if kind not in ("maxsonar", "mux"):
            raise ConfigError(f"rig {rig.name!r}: {where}.kind: expected \"maxsonar\" (own port) "
                              f"or \"mux\" (multiplexer board), got {kind!r}")
        if "port" not in transport:
            raise ConfigError(f"rig {rig.name!r}: {where}.port: missing (the serial port)")
        kinds[spec.name] = kind
        port = aliases.get(transport["port"], transport["port"])
        default = DIRECT_BAUDRATE if kind == "maxsonar" else MUX_BAUDRATE
        baudrates.add(int(transport.get("baudrate", default)))
        first = next(iter(kinds.values()))
        if kind != first:
            raise ConfigError(f"rig {rig.name!r}: {where}.kind: {kind!r}, but sonar[0] is "
                              f"{first!r}; the ring fires in one sequence, so every sonar is on "
                              "its own port or every sonar is on the multiplexer")
        if kind == "maxsonar":
            for other, used in ports.items():
                if used == port:
                    raise ConfigError(f"rig {rig.name!r}: {where}.port: {port} is already the "
                                      f"port of sonar {other!r}")
            ports[spec.name] = port
            continue
        if ports and port not in ports.values():
            raise ConfigError(f"rig {rig.name!r}: {where}.port: {port}, but the multiplexer is "
                              f"on {next(iter(ports.values()))}; one board serves the ring")
        ports[spec.name] = port
        channel = transport.get("channel")
        if isinstance(channel, bool) or not isinstance(channel, int) or channel < 0:
            raise ConfigError(f"rig {rig.name!r}: {where}.channel: expected the board input "
                              f"number (an integer >= 0), got {channel!r}")
        if channel in channels:
            raise ConfigError(f"rig {rig.name!r}: {where}.channel: {channel} is already the "
                              f"input of sonar {channels[channel]!r}")
        channels[channel] = spec.name
    if len(baudrates) > 1:
        raise ConfigError(f"rig {rig.name!r}: sonar transports give different baudrates "
                          f"{sorted(baudrates)}; expected one")
    kind = next(iter(kinds.values()), "maxsonar")
    return SonarWiring(kind, ports, baudrates.pop() if baudrates else DIRECT_BAUDRATE, channels)


def open_ring(rig: Rig, sink: Sink, aliases: dict[str, str] | None = None) -> DirectRing | MuxRing:
    """The driver the rig's wiring calls for (not yet connected)."""
    wiring = sonar_wiring(rig, aliases)
    if wiring.kind == "mux":
        return MuxRing(rig, sink, wiring)
    return DirectRing(rig, sink, wiring)


# --- direct wiring ---------------------------------------------------------------------------

class DirectRing:
    """Every EZ1 on its own port, triggered by the host in the rig's firing order."""

    def __init__(self, rig: Rig, sink: Sink, wiring: SonarWiring, *, reply_timeout: float = 0.3,
                 ) -> None:
        self.specs = {spec.name: spec for spec in rig.sonars}
        self.order = rig.firing.order
        self.spacing = firing_spacing(rig, "the MaxSonar driver")
        self.sink = sink
        self.wiring = wiring
        self.reply_timeout = reply_timeout
        self._readers: dict[str, PortReader | None] = dict.fromkeys(self.order)
        self._framers = {name: LineFramer(b"\r") for name in self.order}
        self._backoff = {name: Backoff() for name in self.order}
        self._retry_at: dict[str, float] = {}
        self._pending: dict[str, tuple[int, float]] = {}  # name -> (trigger ns, deadline)
        self._silent: set[str] = set()
        self._unsolicited: set[str] = set()
        self.identity: dict[str, str] = {}

    def _open(self, name: str) -> PortReader:
        port = self.wiring.ports[name]
        return PortReader(open_port(port, self.wiring.baudrate, f"sonar {name}"))

    def connect(self) -> dict[str, str]:
        """Open every port and check each sensor answers a trigger; DflogError otherwise."""
        try:
            for name in self.order:
                self._readers[name] = self._open(name)
            for name in self.order:
                self._check(name)
        except DflogError:
            self.close()
            raise
        self.identity = {f"sonar.{name}.port": port for name, port in self.wiring.ports.items()}
        return self.identity

    def _check(self, name: str) -> None:
        reader = self._readers[name]
        assert reader is not None
        port = self.wiring.ports[name]
        reader.port.reset_input_buffer()
        reader.write(TRIGGER)
        received = b""
        deadline = time.monotonic() + self.reply_timeout
        while time.monotonic() < deadline:
            received += reader.read()
            if b"\r" in received:
                try:
                    parse_reading(received[:received.index(b"\r")])
                except LineFormatError:
                    break
                return
        raise DeviceError(f"sonar {name} on {port}: no R###<CR> reading within "
                          f"{self.reply_timeout} s of a trigger (got {received[:24]!r}); expected "
                          "an LV-MaxSonar-EZ1 with its RX on the adapter's TX")

    def close(self) -> None:
        for name, reader in self._readers.items():
            if reader is not None:
                reader.close()
            self._readers[name] = None

    def run(self, stop: threading.Event) -> None:
        """Fire and read until ``stop``; a lost port is reopened with backoff."""
        for framer in self._framers.values():
            framer.reset(drop_first=False)  # connect() drained the ports
        index = 0
        next_fire = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_fire:
                self._fire(self.order[index], now)
                index = (index + 1) % len(self.order)
                next_fire += self.spacing
                if now - next_fire > self.spacing:
                    next_fire = now + self.spacing  # fell behind: keep the spacing
            self._reconnect(now)
            self._read_ready(max(next_fire - time.monotonic(), 0.0))
            self._expire(time.monotonic())
        deadline = time.monotonic() + 2 * (RANGING_S + SERIAL_S)
        while self._pending and time.monotonic() < deadline:  # readings still in flight
            self._read_ready(0.01)
        self.close()

    def _fire(self, name: str, now: float) -> None:
        reader = self._readers[name]
        if reader is None:
            return
        if name in self._pending:
            self._missed(name)
        try:
            reader.write(TRIGGER)
        except (serial.SerialException, OSError) as error:
            self._lost(name, error)
            return
        self._pending[name] = (host_time_ns(), now + max(4 * self.spacing,
                                                         2 * (RANGING_S + SERIAL_S)))

    def _read_ready(self, timeout: float) -> None:
        readers = {reader.fileno(): name for name, reader in self._readers.items() if reader}
        if not readers:
            time.sleep(timeout)
            return
        ready, _, _ = select.select(list(readers), [], [], timeout)
        arrival = host_time_ns()
        for fd in ready:
            name = readers[fd]
            reader = self._readers[name]
            assert reader is not None
            try:
                self._framers[name].feed(reader.read())
            except (serial.SerialException, OSError) as error:
                self._lost(name, error)
                continue
            while (frame := self._framers[name].next_line()) is not None:
                self._frame(name, frame, arrival)

    def _frame(self, name: str, frame: bytes, arrival: int) -> None:
        try:
            inches, skipped = parse_reading(frame)
        except LineFormatError as error:
            self.sink.event(name, "resync", f"frame dropped: {error}")
            return
        if skipped:
            self.sink.event(name, "resync", f"skipped {skipped} bytes before the reading")
        pending = self._pending.pop(name, None)
        if pending is None:
            if name not in self._unsolicited:
                self._unsolicited.add(name)
                self.sink.event(name, "device", "reading without a trigger dropped (is the "
                                "sensor free-running? its RX belongs on the adapter's TX)")
            return
        if name in self._silent:
            self._silent.discard(name)
            self.sink.event(name, "timeout", "readings again", INFO)
        spec = self.specs[name]
        self.sink.publish(spec.topic, range_message(spec, inches, pending[0]), arrival)

    def _missed(self, name: str) -> None:
        self._pending.pop(name, None)
        if name not in self._silent:
            self._silent.add(name)
            self.sink.event(name, "timeout", "no reading after a trigger")

    def _expire(self, now: float) -> None:
        for name, (_, deadline) in list(self._pending.items()):
            if now > deadline:
                self._missed(name)

    def _lost(self, name: str, error: Exception) -> None:
        reader = self._readers[name]
        if reader is not None:
            reader.close()
        self._readers[name] = None
        self._pending.pop(name, None)
        self._backoff[name].start()
        self._retry_at[name] = time.monotonic() + self._backoff[name].next_delay()
        self.sink.event(name, "disconnect", f"lost {self.wiring.ports[name]}: {error}")

    def _reconnect(self, now: float) -> None:
        for name, when in list(self._retry_at.items()):
            if now < when:
                continue
            try:
                self._readers[name] = self._open(name)
            except DflogError:
                self._retry_at[name] = now + self._backoff[name].next_delay()
                continue
            del self._retry_at[name]
            self._framers[name].reset(drop_first=True)
            self.sink.event(name, "reconnect", f"reconnected to {self.wiring.ports[name]} "
                            f"after {self._backoff[name].elapsed():.1f} s")


# --- multiplexer board -----------------------------------------------------------------------

class MuxRing(LineBoard):
    """The ring behind the sonar multiplexer board (protocol in docs/protocols.md)."""

    what = "sonar multiplexer"
    identity_name = MUX_IDENTITY
    source = "sonar"
    prefix = "sonar.mux"

    def __init__(self, rig: Rig, sink: Sink, wiring: SonarWiring, *,
                 reply_timeout: float = 1.0) -> None:
        super().__init__(sink, next(iter(wiring.ports.values())), wiring.baudrate,
                         reply_timeout=reply_timeout)
        self.specs = {spec.name: spec for spec in rig.sonars}
        by_name = {name: channel for channel, name in wiring.channels.items()}
        self.sequence = [by_name[name] for name in rig.firing.order]
        self.spacing = firing_spacing(rig, "the sonar multiplexer")
        self.wiring = wiring

    def configure(self) -> None:
        if len(self.identified) > 3:
            self.identity["sonar.mux.inputs"] = self.identified[3]
        spacing_ms = round(self.spacing * 1000)
        answer = self.ask(encode_sentence("C", spacing_ms, *self.sequence), "C")
        if answer[1:] != ["OK"]:
            raise DeviceError(f"sonar multiplexer on {self.port}: refused the firing sequence "
                              f"{self.sequence} at {spacing_ms} ms: {','.join(answer)}")

    def latency_ns(self) -> int:
        line_s = 24 * 10 / self.baudrate  # one $R sentence
        return round((RANGING_S + SERIAL_S + line_s) * 1e9)

    def stall_after(self) -> float:
        return max(1.0, 5 * self.spacing * len(self.sequence))

    def handle(self, fields: list[str], arrival_ns: int) -> bool:
        if fields[0] != "R":
            return False
        try:
            channel, inches, board_ms = (int(field) for field in fields[1:4])
        except ValueError:
            self.sink.event(self.source, "device", f"malformed reading {fields!r}")
            return False
        name = self.wiring.channels.get(channel)
        if name is None or not MIN_INCHES <= inches <= MAX_INCHES:
            self.sink.event(self.source, "device", f"reading {fields!r}: unknown input or a "
                            "range outside 6..254 inches")
            return False
        spec = self.specs[name]
        stamp = self.board_time(board_ms, arrival_ns)
        self.sink.publish(spec.topic, range_message(spec, inches, stamp), arrival_ns)
        return True
