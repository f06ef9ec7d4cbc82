"""The signal that stops a command, noted where its handler raises it, so that one dropped on
the way is raised again at the command's next progress step.

C code can drop a ``KeyboardInterrupt`` a handler raised: LLVM's callbacks while numba loads a
kernel, finalizers, ``PyObject_HasAttr``. The command would then run to its end and exit 0.
"""

from __future__ import annotations

import signal
from types import FrameType

_noted: list[int] = []


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is like Ctrl-C is, so cleanups run alike."""


def stop(signum: int, frame: FrameType | None) -> None:
    """The handler of SIGINT and SIGTERM while a command runs."""
    _noted[:] = [signum]
    _raise(signum)


def raise_noted() -> None:
    """At a progress step: raise the signal that stopped the command again, if one did (it was
    dropped: a raised one does not come back to a progress step)."""
    if _noted:
        _raise(_noted[0])


def forget() -> None:
    """The command has ended, its interrupt handled."""
    _noted.clear()


def _raise(signum: int) -> None:
    raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt
