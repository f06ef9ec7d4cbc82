"""A microcontroller board on a serial port speaking the ``$...*HH`` sentences of
docs/protocols.md: identify it, configure it, read its sentences, map its clock, reconnect.

Subclasses (the sonar multiplexer, the odometry board) say how to configure the board and what
to do with each data sentence.
"""

from __future__ import annotations

import contextlib
import threading
import time

import serial

from dflog.errors import DeviceError, DflogError
from dflog.recording.messages import INFO
from recorders.drivers.clock import DeviceClock, Unwrapper, host_time_ns
from recorders.drivers.serialport import (
    Backoff,
    PortReader,
    Watchdog,
    bring_up_or_close,
    open_port,
)
from recorders.drivers.sink import Sink
from recorders.protocols.lineproto import (
    LineChecksumError,
    LineFormatError,
    LineFramer,
    decode_sentence,
    encode_sentence,
)


class LineBoard:
    """The life of a board: ``connect()`` (DflogError naming the port), ``run(stop)``."""

    what = "board"  # in messages: "sonar multiplexer", "odometry board"
    identity_name = ""  # what the board answers to $I
    source = "board"  # event source
    prefix = "board"  # of its session metadata keys

    def __init__(self, sink: Sink, port: str, baudrate: int, *,
                 reply_timeout: float = 1.0) -> None:
        self.sink = sink
        self.port = port
        self.baudrate = baudrate
        self.reply_timeout = reply_timeout
        self.identity: dict[str, str] = {}
        self.identified: list[str] = []
        self._reader: PortReader | None = None
        self._framer = LineFramer(drop_first=False)
        self._clock: DeviceClock | None = None
        self._board_ms = Unwrapper(32)

    # -- what a board is

    def configure(self) -> None:
        """Send the configuration (after $I, whose answer is ``identified``); DflogError when
        the board refuses it."""

    def latency_ns(self) -> int:
        """From the board's clock at the measurement to the sentence's arrival, as documented."""
        raise NotImplementedError

    def stall_after(self) -> float:
        """Seconds without a byte after which the board is configured again."""
        return 1.0

    def handle(self, fields: list[str], arrival_ns: int) -> bool:
        """One data sentence; True if it gave a message."""
        raise NotImplementedError

    # -- connection

    def connect(self) -> dict[str, str]:
        """Open, identify and configure the board; DflogError naming the port otherwise."""
        self._reader = PortReader(open_port(self.port, self.baudrate, self.what))
        bring_up_or_close(self.what, self.port, self._bring_up, self.close)
        return self.identity

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def _bring_up(self) -> None:
        self._framer.reset(drop_first=False)  # a partial first line fails to decode: skipped
        answer = self.ask(encode_sentence("I"), "I")
        if len(answer) < 3 or answer[1] != self.identity_name:
            raise DeviceError(f"{self.what} on {self.port}: identified as {answer!r}, "
                              f"expected {self.identity_name}")
        self.identified = answer
        self.identity = {f"{self.prefix}.port": self.port,
                         f"{self.prefix}.firmware": answer[2]}
        self.configure()
        self._clock = DeviceClock(latency_ns=self.latency_ns())
        self._board_ms = Unwrapper(32)

    def ask(self, request: bytes, kind: str) -> list[str]:
        """Send a request; the fields of the board's next answer of the same kind."""
        assert self._reader is not None
        self._reader.write(request)
        heard = b""
        deadline = time.monotonic() + self.reply_timeout
        while time.monotonic() < deadline:
            data = self._reader.read()
            heard = (heard + data)[-64:]
            self._framer.feed(data)
            while (line := self._framer.next_line()) is not None:
                try:
                    fields = decode_sentence(line[line.rfind(b"$"):])
                except LineFormatError:
                    continue
                if fields[0] == kind:
                    return fields
        raise DeviceError(f"{self.what} on {self.port}: no ${kind} answer within "
                          f"{self.reply_timeout} s (heard {heard[-32:]!r}); expected the board "
                          "of docs/protocols.md")

    # -- reading

    def run(self, stop: threading.Event) -> None:
        """Read until ``stop``; reconnects with backoff after an unplug."""
        backoff = Backoff()
        while not stop.is_set():
            if self._reader is None:
                try:
                    self.connect()
                except DflogError as error:
                    if backoff.attempts == 0:
                        self.sink.event(self.source, "waiting", f"{error}; retrying", INFO)
                    stop.wait(backoff.next_delay())
                    continue
                self.sink.event(self.source, "reconnect", f"reconnected to {self.port} after "
                                f"{backoff.elapsed():.1f} s")
                backoff.reset()
            try:
                self._stream(stop)
            except (serial.SerialException, OSError, DflogError) as error:
                self.sink.event(self.source, "disconnect", f"lost {self.port}: {error}")
                self.close()
                backoff.start()
        if self._reader is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self._reader.write(encode_sentence("X"))  # stop the board streaming
        self.close()

    def _stream(self, stop: threading.Event) -> None:
        assert self._reader is not None
        watchdog = Watchdog(self.stall_after())
        while (data := self._reader.read_until(stop)) is not None:
            arrival = host_time_ns()
            self._framer.feed(data)
            useful = False
            while (line := self._framer.next_line()) is not None:
                fields = self._sentence(line)
                useful |= fields is not None and self.handle(fields, arrival)
            watchdog.heard(data, useful)
            if (stalled := watchdog.stalled()) is not None:
                self.sink.event(self.source, "stall", f"{stalled}: configuring the board again")
                self._bring_up()
                watchdog.reset()

    def _sentence(self, line: bytes) -> list[str] | None:
        """The fields of a line, starting at its last ``$`` (garbage and cut lines before it
        cost nothing else); None, with an event, when it is damaged."""
        start = line.rfind(b"$")
        if start < 0:
            self.sink.event(self.source, "resync", f"line without a sentence: {line[:24]!r}")
            return None
        if start:
            self.sink.event(self.source, "resync", f"skipped {start} bytes before a sentence")
        try:
            return decode_sentence(line[start:])
        except LineChecksumError as error:
            self.sink.event(self.source, "checksum", f"sentence dropped: {error}")
        except LineFormatError as error:
            self.sink.event(self.source, "resync", f"line dropped: {error}")
        return None

    def board_time(self, board_ms: int, arrival_ns: int) -> int:
        """The host time (ns) of a board clock reading; a clock step becomes an event."""
        assert self._clock is not None
        device_ns = self._board_ms.unwrap(board_ms % (1 << 32)) * 1_000_000
        jump = self._clock.observe(device_ns, arrival_ns)
        if jump is not None:
            self.sink.event(self.source, "clock", f"board clock jumped by {jump / 1e6:+.1f} ms")
        return self._clock.to_host(device_ns)
