"""A device and its driver on virtual time: the real driver against the real emulator over an
in-memory wire, so that clock mappings are measured against exactly known times, whatever the
machine's load."""

from __future__ import annotations

import threading
from types import ModuleType, SimpleNamespace

import pytest
import serial

from dflog.errors import DeviceError
from recorders.drivers.serialport import Backoff
from recorders.emulators.device import EmulatedDevice


class VirtualTime:
    """The one clock of a device and its host, moved only by the wire below."""

    def __init__(self) -> None:
        self.now = 1000.0  # monotonic s

    def monotonic(self) -> float:
        return self.now

    def host_ns(self) -> int:
        return 1_700_000_000_000_000_000 + round(self.now * 1e9)

    def install(self, monkeypatch: pytest.MonkeyPatch, *, times: tuple[ModuleType, ...] = (),
                host_times: tuple[ModuleType, ...] = ()) -> None:
        """Make this the ``time`` module of ``times`` and the ``host_time_ns`` of
        ``host_times``."""
        for module in times:
            monkeypatch.setattr(module, "time", self)
        for module in host_times:
            monkeypatch.setattr(module, "host_time_ns", self.host_ns)

    def backoff(self) -> type[Backoff]:
        """A :class:`Backoff` whose delays pass on this clock (the driver waits 0 s of real
        time for each)."""
        clock = self

        class VirtualBackoff(Backoff):
            def next_delay(self) -> float:
                clock.now += super().next_delay()
                return 0.0

        return VirtualBackoff

    def select_module(self, wires: list[Wire]) -> SimpleNamespace:
        """A ``select`` module for drivers that wait on several wires: ``select.select`` moves
        this clock on, ticking their devices, until one of them has something to read or the
        timeout has passed."""
        by_fd = {wire.fileno(): wire for wire in wires}

        def select(readers: list[int], _writers: list, _errors: list,
                   timeout: float) -> tuple[list[int], list, list]:
            limit = self.now + timeout
            while True:
                waiting = [by_fd[fd] for fd in readers]
                for wire in waiting:
                    assert wire.device is not None
                    wire.device._timed_faults(self.now)
                ready = [fd for fd in readers if by_fd[fd].inbox]
                if ready or not waiting:
                    return ready, [], []
                due = min(wire.device.tick(self.now) for wire in waiting  # type: ignore[union-attr]
                          if wire.plugged)
                if any(wire.inbox for wire in waiting):
                    continue
                if due > limit:
                    self.now = max(limit, self.now)
                    return [], [], []
                self.now = max(due, self.now)

        return SimpleNamespace(select=select)


class Wire:
    """A serial port (the part of ``serial.Serial`` the drivers use) joined to an emulator's
    port (``PtyPort``'s ``send``) on virtual time: a request reaches the device ``OUT_S``
    after it is written and the writer goes on ``BACK_S`` later, but every ``held_every``-th
    write is held up ``HICCUP_S`` (a scheduling hiccup: the midpoint of that exchange is 15 ms
    late).
    When nothing waits, reading moves the time on to the device's next frame, which comes
    ``OUT_S`` after the device sent it (plus ``HICCUP_S`` for every ``late_every``-th delivery,
    a driver held up on a loaded host), until ``stop`` is set. Clock jumps and unplugs asked of
    the device happen when the driver next reads or opens the port; unplugged, the wire fails
    as a vanished USB device does, and opening it fails as a missing port does."""

    OUT_S, BACK_S, HICCUP_S = 0.001, 0.001, 0.031

    def __init__(self, clock: VirtualTime, stop: threading.Event, *, late_every: int = 0,
                 held_every: int = 4) -> None:
        self.clock = clock
        self.stop = stop
        self.late_every = late_every
        self.held_every = held_every
        self.device: EmulatedDevice | None = None
        self.inbox = bytearray()
        self.writes = 0
        self.deliveries = 0
        self.closed = False
        self.plugged = True

    def open(self) -> Wire:
        """What ``open_port`` gives the driver."""
        assert self.device is not None
        self.device._timed_faults(self.clock.now)
        if not self.plugged:
            raise DeviceError("port wire does not exist (is the device plugged in?)")
        self.closed = False
        return self

    def unplug(self) -> None:  # the emulator's side, as PtyPort's
        self.plugged = False
        self.inbox.clear()

    def plug(self) -> None:
        self.plugged = True

    def _check_plugged(self) -> None:
        if not self.plugged:
            raise serial.SerialException("device reports readiness to read but returned no "
                                         "data (device disconnected or multiple access on port?)")

    def send(self, data: bytes) -> bool:  # the emulator's side
        if self.plugged:
            self.inbox += data
        return self.plugged

    def write(self, data: bytes) -> None:
        assert self.device is not None
        self._check_plugged()
        self.clock.now += self.OUT_S
        self.device.receive(data, self.clock.now)
        self.writes += 1
        held = self.held_every and self.writes % self.held_every == 0
        self.clock.now += self.HICCUP_S if held else self.BACK_S

    @property
    def in_waiting(self) -> int:
        assert self.device is not None
        self.device._timed_faults(self.clock.now)
        self._check_plugged()
        due, limit = self.clock.now, self.clock.now + 1.0
        while not self.inbox and not self.stop.is_set() and self.clock.now < limit:
            due = self.device.tick(max(due, self.clock.now))
            if not self.inbox:
                self.clock.now = max(due, self.clock.now)
        if self.inbox:
            self.deliveries += 1
            late = self.late_every and self.deliveries % self.late_every == 0
            self.clock.now += self.OUT_S + (self.HICCUP_S if late else 0.0)
        return len(self.inbox)

    def fileno(self) -> int:
        return id(self)

    def reset_input_buffer(self) -> None:
        self.inbox.clear()

    def read(self, size: int) -> bytes:
        data = bytes(self.inbox[:size])
        del self.inbox[:size]
        return data

    def close(self) -> None:
        self.closed = True
