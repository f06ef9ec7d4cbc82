"""The signal that stops a command, noted where its handler raises it, so that one dropped on
the way is raised again at the command's next progress step.

C code can drop a ``KeyboardInterrupt`` a handler raised: LLVM's callbacks while numba loads a
kernel, finalizers, ``PyObject_HasAttr``. The command would then run to its end and exit 0.
Where it is known to happen, the signals wait instead (``dflog.signals``): while numba loads a
kernel (``analysis.kernels``) and while a module of ``FRAGILE_IMPORTS`` loads (``DeferredImports``).
"""

from __future__ import annotations

import importlib.abc
import signal
import sys
from collections.abc import Sequence
from importlib.machinery import ModuleSpec
from types import FrameType, ModuleType

from dflog.signals import signals_deferred

_noted: list[int] = []

# Packages whose loading turns a KeyboardInterrupt raised inside it into another error, a
# traceback and exit 1 for a Ctrl-C at start-up: polars' extension module initialising
# ("TypeError: expected a message argument", "PanicException: ... KeyboardInterrupt"), numba's
# hundreds of classes (Python 3.11 wraps an exception in a descriptor's __set_name__, e.g.
# cached_property's, in "RuntimeError: Error calling __set_name__").
FRAGILE_IMPORTS = frozenset({"polars", "numba"})


class Interrupted(KeyboardInterrupt):
    """SIGINT (Ctrl-C), as the handler raises it. Not a bare KeyboardInterrupt: Python takes one
    that leaves code run from a string (``exec``, ``eval``: dataclasses, numba's generated code,
    ``PyRun_String`` in extension modules) as unhandled, even when a caller catches it, and then
    ends the process by SIGINT instead of with its exit status."""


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
    raise Terminated if signum == signal.SIGTERM else Interrupted


class DeferredImports(importlib.abc.MetaPathFinder):
    """First on ``sys.meta_path`` while a command runs: each package of ``FRAGILE_IMPORTS``
    is created and executed (its submodules and extension modules with it) with SIGINT and
    SIGTERM deferred, and a signal noted meanwhile is raised as the import returns."""

    def find_spec(self, name: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        if name not in FRAGILE_IMPORTS:
            return None
        for finder in sys.meta_path:
            if finder is not self and hasattr(finder, "find_spec"):
                spec = finder.find_spec(name, path, target)
                if spec is not None:
                    if spec.loader is not None:
                        spec.loader = _DeferredLoader(spec.loader)
                    return spec
        return None


class _DeferredLoader(importlib.abc.Loader):
    def __init__(self, loader: importlib.abc.Loader) -> None:
        self.loader = loader

    def create_module(self, spec: ModuleSpec) -> ModuleType | None:
        with signals_deferred():  # an extension module initialises here
            return self.loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        # the module sees its own loader (importlib.resources, reloads)
        module.__loader__ = module.__spec__.loader = self.loader
        with signals_deferred():
            self.loader.exec_module(module)
