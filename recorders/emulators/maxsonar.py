"""Emulated LV-MaxSonar-EZ1 sensors: one per port (triggered by a byte), or a multiplexer board.

Timing follows the EZ1: a reading is sent one measurement cycle (49 ms) plus its 9600-baud
transfer after the trigger, whatever ``measure`` returns (whole inches, 6..254). The board
speaks the ``$...*HH`` protocol of docs/protocols.md.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

import numpy as np

from recorders.drivers.clock import host_time_ns
from recorders.drivers.maxsonar import MUX_IDENTITY, RANGING_S, SERIAL_S, TRIGGER
from recorders.emulators.board import LineBoardEmulator
from recorders.emulators.device import DeviceTimer, EmulatedDevice
from recorders.emulators.pty import PtyPort
from recorders.protocols.lineproto import encode_sentence

Measure = Callable[[float], int]  # world time (s) -> inches


class DirectSonarEmulator(EmulatedDevice):
    """One EZ1 on its own port: each 0x00 byte triggers one ``R###<CR>`` reading."""

    def __init__(self, port: PtyPort, name: str, measure: Measure, **options) -> None:
        super().__init__(port, **options)
        self.name = name
        self.measure = measure
        self.timer = DeviceTimer()
        self._due: tuple[float, bytes] | None = None

    def power_up(self) -> None:
        self._due = None

    def receive(self, data: bytes, now: float) -> None:
        if TRIGGER in data and self._due is None:  # a pulse during a cycle is ignored
            inches = int(self.measure(self.world_time(now)))
            self._due = (now + self.scaled(RANGING_S + SERIAL_S), b"R%03d\r" % inches)

    def tick(self, now: float) -> float:
        if self._due is not None and now >= self._due[0]:
            self.stream(self._due[1], "reading")
            self._due = None
        return self._due[0] if self._due else now + 0.05

    def flip_positions(self, frame: bytes) -> np.ndarray:
        """Only the framing bytes: the EZ1 has no checksum, a flipped digit goes unnoticed."""
        raw = np.frombuffer(frame, np.uint8)
        return np.flatnonzero((raw == ord("R")) | (raw == 0x0D))


class MuxSonarEmulator(LineBoardEmulator):
    """The multiplexer board: strobes its inputs in the configured order and spacing."""

    name = "sonar-mux"

    def __init__(self, port: PtyPort, measures: dict[int, Measure], **options) -> None:
        super().__init__(port, **options)
        self.measures = measures
        self._sends: deque[tuple[float, bytes]] = deque()
        self.fired: deque[tuple[int, int]] = deque(maxlen=4096)  # (input, host ns of trigger)

    def power_up(self) -> None:
        super().power_up()
        self._sends.clear()
        self._sequence: list[int] = []
        self._spacing = 0.0
        self._next = 0
        self._next_fire = 0.0

    def identity(self) -> list[object]:
        return [MUX_IDENTITY, "1.0", len(self.measures)]

    def configure(self, fields: list[str], now: float) -> bool:
        if fields[0] != "C":
            return False
        try:
            spacing_ms, *sequence = (int(field) for field in fields[1:])
        except ValueError:
            sequence, spacing_ms = [], 0
        if not sequence or spacing_ms <= 0 or any(ch not in self.measures for ch in sequence):
            self.reply(encode_sentence("C", "ERR"))
            return True
        self._sequence, self._spacing = sequence, spacing_ms / 1000.0
        self._next, self._next_fire = 0, now
        self._sends.clear()
        self.reply(encode_sentence("C", "OK"))
        return True

    def stop_streaming(self) -> None:
        self._sequence = []
        self._sends.clear()

    def tick(self, now: float) -> float:
        if self._sequence and now >= self._next_fire:
            channel = self._sequence[self._next]
            board_ms = self.timer.ms(self._next_fire) % (1 << 32)
            inches = int(self.measures[channel](self.world_time(self._next_fire)))
            fired_ns = host_time_ns() - round((time.monotonic() - self._next_fire) * 1e9)
            self.fired.append((channel, fired_ns))
            self._sends.append((self._next_fire + self.scaled(RANGING_S + SERIAL_S),
                                encode_sentence("R", channel, inches, board_ms)))
            self._next = (self._next + 1) % len(self._sequence)
            self._next_fire += self.scaled(self._spacing)
            if now - self._next_fire > self.scaled(self._spacing):
                self._next_fire = now
        while self._sends and self._sends[0][0] <= now:
            self.stream(self._sends.popleft()[1], "reading")
        due = [self._sends[0][0]] if self._sends else []
        if self._sequence:
            due.append(self._next_fire)
        return min(due, default=now + 0.05)
