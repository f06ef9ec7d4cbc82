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

    def __init__(self, path: Path, buffer_limit: int = 64 * 1024) -> None:
        self.path = Path(path)
        self.buffer_limit = buffer_limit
        self._master: int | None = None
        self._slave: int | None = None
        self._pending = bytearray()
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
        self._pending.clear()  # the bytes in flight go with the device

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

    @property
    def pending(self) -> int:
        """Bytes accepted by :meth:`send` that the driver's side has not taken yet."""
        return len(self._pending)

    def send(self, data: bytes) -> bool:
        """Queue ``data`` behind what is pending and write what the pty takes. False (nothing
        queued) when that would hold more than ``buffer_limit``: the device overruns then,
        it does not wait (the limit stands for the host's USB serial buffers)."""
        if self._master is None:
            return False
        self.flush()
        if len(self._pending) + len(data) > self.buffer_limit:
            return False
        self._pending += data
        self.flush()
        return True

    def flush(self) -> None:
        """Write as much of the pending bytes as the pty accepts now."""
        while self._pending and self._master is not None:
            try:
                sent = os.write(self._master, self._pending)
            except BlockingIOError:
                return
            del self._pending[:sent]

    def close(self) -> None:
        self.unplug()
