"""Serial ports the way the drivers need them: exclusive, buffered by the driver, never blocking.

pyserial's ``readline()`` without a timeout can block forever and spins; the drivers instead read
``in_waiting or 1`` bytes with a short timeout into their own buffers. An unplugged USB device
shows up as a read that reports readiness but returns no data (a ``SerialException``); the drivers
then close the port and reopen it with :class:`Backoff`.
"""

from __future__ import annotations

import contextlib
import errno
import os
import threading
import time
from collections.abc import Callable

import serial

from dflog.errors import DeviceError, DflogError

READ_TIMEOUT_S = 0.05
STOP_DRAIN_S = 0.3  # after a stop, how long a driver goes on reading what is in flight


def open_port(path: str, baudrate: int, what: str) -> serial.Serial:
    """Open ``path`` exclusively (8N1, no flow control); DflogError naming the port otherwise."""
    if not os.path.exists(path):
        raise DeviceError(f"{what}: port {path} does not exist (is the device plugged in?)")
    try:
        return serial.Serial(path, baudrate, timeout=READ_TIMEOUT_S, write_timeout=1.0,
                             exclusive=True)
    except serial.SerialException as error:
        cause = error.args[0] if error.args else None
        text = str(error)
        if cause == errno.EAGAIN or "exclusively lock" in text:
            raise DeviceError(f"{what}: port {path} is busy (another program holds it)") from None
        if cause == errno.EACCES or "Permission denied" in text:
            raise DeviceError(f"{what}: no permission to open {path} (is the user in the "
                              "dialout group?)") from None
        raise DeviceError(f"{what}: cannot open port {path}: {text}") from None


def bring_up_or_close(what: str, path: str, bring_up: Callable[[], None],
                      close: Callable[[], None]) -> None:
    """Run ``bring_up`` on a port just opened; when it fails, close the port and raise one
    DflogError naming the port (a serial or OS error becomes one)."""
    try:
        bring_up()
    except (DflogError, serial.SerialException, OSError) as error:
        close()
        if isinstance(error, DflogError):
            raise
        raise DeviceError(f"{what} on {path}: {error}") from None


class PortReader:
    """Reads whatever a port has (``in_waiting or 1`` bytes, short timeout) and writes requests."""

    def __init__(self, port: serial.Serial) -> None:
        self.port = port
        self._stopped_at: float | None = None

    def read(self) -> bytes:
        """The bytes waiting, or what arrives within the port timeout (b"" if nothing)."""
        return self.port.read(self.port.in_waiting or 1)

    def read_until(self, stop: threading.Event) -> bytes | None:
        """Like :meth:`read`; once ``stop`` is set, goes on returning what is still in flight
        until nothing comes (or for at most ``STOP_DRAIN_S``), then returns None."""
        data = self.read()
        if not stop.is_set():
            return data
        if self._stopped_at is None:
            self._stopped_at = time.monotonic()
        if not data or time.monotonic() - self._stopped_at > STOP_DRAIN_S:
            return None
        return data

    def write(self, data: bytes) -> None:
        self.port.write(data)

    def fileno(self) -> int:
        return self.port.fileno()

    def close(self) -> None:
        with contextlib.suppress(serial.SerialException, OSError):  # the device is gone
            self.port.close()


class Backoff:
    """Growing delays between reconnection attempts (0.1 s doubling up to ``limit``)."""

    def __init__(self, first: float = 0.1, limit: float = 2.0) -> None:
        self.first = first
        self.limit = limit
        self._delay = first
        self._since = time.monotonic()
        self.attempts = 0  # failed attempts since the device was lost

    def start(self) -> None:
        """The device was lost now."""
        self.reset()
        self._since = time.monotonic()

    def next_delay(self) -> float:
        self.attempts += 1
        delay = self._delay
        self._delay = min(self._delay * 2.0, self.limit)
        return delay

    def elapsed(self) -> float:
        """Seconds since the device was lost."""
        return time.monotonic() - self._since

    def reset(self) -> None:
        self._delay = self.first
        self.attempts = 0


class Watchdog:
    """Tells a device that went quiet (no bytes for ``quiet_s``) or babbles (bytes, but nothing
    usable for five times as long) from a host that was merely slow to read: after a stall of
    the host, the first read finds the device's bytes waiting."""

    def __init__(self, quiet_s: float) -> None:
        self.quiet_s = quiet_s
        self.reset()

    def reset(self) -> None:
        self._bytes = self._useful = time.monotonic()

    def heard(self, data: bytes, useful: bool) -> None:
        now = time.monotonic()
        if data:
            self._bytes = now
        if useful:
            self._useful = now

    def stalled(self) -> str | None:
        """Why the device looks stuck, or None."""
        now = time.monotonic()
        if now - self._bytes > self.quiet_s:
            return f"nothing for {self.quiet_s:.1f} s"
        if now - self._useful > 5 * self.quiet_s:
            return f"nothing usable for {5 * self.quiet_s:.1f} s"
        return None
