"""What the two line-protocol boards (sonar multiplexer, odometry) share: ``$...*HH`` sentences
(docs/protocols.md), ``I`` answered with the identity, ``X`` stopping the stream, and a bad
checksum or an unknown command answered with an ``E`` sentence."""

from __future__ import annotations

from recorders.emulators.device import DeviceTimer, EmulatedDevice
from recorders.emulators.pty import PtyPort
from recorders.protocols.lineproto import (
    LineFormatError,
    LineFramer,
    decode_sentence,
    encode_sentence,
)


class LineBoardEmulator(EmulatedDevice):
    """A board with its own millisecond clock that streams sentences once configured."""

    def __init__(self, port: PtyPort, *, clock_start_ms: int = 0, clock_drift_ppm: float = 0.0,
                 **options) -> None:
        super().__init__(port, **options)
        self.timer = DeviceTimer(clock_start_ms, clock_drift_ppm)
        self._framer = LineFramer(drop_first=False)

    def power_up(self) -> None:
        self.timer.reset(self.timer.start_ms)
        self._framer.reset(drop_first=False)

    def identity(self) -> list[object]:
        """The fields of the ``I`` answer after the ``I``."""
        raise NotImplementedError

    def configure(self, fields: list[str], now: float) -> bool:
        """Handle a board-specific command (and reply); False if the command is unknown."""
        raise NotImplementedError

    def stop_streaming(self) -> None:
        raise NotImplementedError

    def receive(self, data: bytes, now: float) -> None:
        self._framer.feed(data)
        while (line := self._framer.next_line()) is not None:
            try:
                fields = decode_sentence(line)
            except LineFormatError:
                self.reply(encode_sentence("E", "checksum"))
                continue
            if fields[0] == "I":
                self.reply(encode_sentence("I", *self.identity()))
            elif fields[0] == "X":
                self.stop_streaming()
                self.reply(encode_sentence("X", "OK"))
            elif not self.configure(fields, now):
                self.reply(encode_sentence("E", "unknown", fields[0]))
