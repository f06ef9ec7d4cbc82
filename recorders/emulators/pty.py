"""The device end of a pseudo-terminal, at a stable path a driver can reopen after an "unplug".

``os.openpty()`` gives a master (the device side, driven by the emulator) and a slave (the port
the driver opens with pyserial). The slave is put in raw mode; ptys ignore the baud rate, so the
emulator paces its own output. The driver is given a symlink (like ``/dev/serial/by-id/...``):
an unplug closes the pty and removes the link, a replug makes a new pty behind the same link.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import time
import tty
from pathlib import Path

_READ_SIZE = 1 << 16


class PtyPort:
    """One emulated serial device: ``path`` is what the driver opens."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._master: int | None = None
        self._slave: int | None = None
        self.plug()

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def plug(self) -> None:
        """Create a new pty behind ``path`` (a fresh device node, as after a USB replug)."""
        if self._master is not None:
            return
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        staging = self.path.with_name(self.path.name + ".new")
        with contextlib.suppress(FileNotFoundError):
            staging.unlink()
        os.symlink(os.ttyname(slave), staging)
        os.replace(staging, self.path)

    def unplug(self) -> None:
        """Remove the device: the driver's reads fail and the path disappears."""
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None

    def read(self, timeout: float) -> bytes:
        """What the driver wrote, waiting up to ``timeout`` s (b"" if nothing or unplugged)."""
        if self._master is None:
            time.sleep(max(timeout, 0.0))
            return b""
        ready, _, _ = select.select([self._master], [], [], max(timeout, 0.0))
        if not ready:
            return b""
        try:
            return os.read(self._master, _READ_SIZE)
        except BlockingIOError:
            return b""
        except OSError as error:
            if error.errno == errno.EIO:  # no reader on the slave side right now
                return b""
            raise

    def write(self, data: bytes, timeout: float = 0.05) -> int:
        """Send ``data``; returns how much went out before the driver's buffer stayed full
        for ``timeout`` s (a real device overruns then, it does not wait)."""
        if self._master is None:
            return 0
        sent = 0
        deadline = time.monotonic() + timeout
        view = memoryview(data)
        while sent < len(data):
            try:
                sent += os.write(self._master, view[sent:])
            except BlockingIOError:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                select.select([], [self._master], [], remaining)
        return sent

    def close(self) -> None:
        self.unplug()
