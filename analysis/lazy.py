"""Names of a package imported on first use (PEP 562), so that importing the package, or one
light module of it, does not load every heavy module it can reach.

A function may also be handed out before its module is imported at all (``DeferredFunction``):
``from analysis import build_maps`` then costs nothing, and the build's modules and kernels load
when the build is first run, not when a notebook's first cell imports the name.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Collection
from typing import Any


# A stand-in for function ``name`` of ``module`` that imports the module on its first call.
# Its docstring, signature (through ``__wrapped__``, as ``inspect.signature`` and IPython's
# ``?`` follow it) and help are the function's own; asking for them imports the module too.
# (No class docstring: ``__doc__`` is the function's, below.)
class DeferredFunction:
    def __init__(self, module: str, name: str) -> None:
        self._home = module
        self.__name__ = self.__qualname__ = name

    @property
    def __wrapped__(self) -> Callable[..., Any]:
        """The function itself (its module imported on the first look)."""
        return getattr(importlib.import_module(self._home), self.__name__)

    @property
    def __doc__(self) -> str | None:  # type: ignore[override]
        return self.__wrapped__.__doc__

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.__wrapped__(*args, **kwargs)

    def __repr__(self) -> str:
        return f"<function {self._home}.{self.__name__}, imported on its first call>"


def lazy_exports(package: str, homes: dict[str, str], deferred: Collection[str] = ()
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``: each name of ``homes`` (name -> the
    module that defines it) is imported when first asked for, then kept in the package; a name
    in ``deferred`` (a function) is a ``DeferredFunction``, its module imported on its first
    call."""

    def getattr_(name: str) -> Any:
        if name not in homes:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = (DeferredFunction(homes[name], name) if name in deferred
                 else getattr(importlib.import_module(homes[name]), name))
        setattr(sys.modules[package], name, value)
        return value

    def dir_() -> list[str]:
        return sorted({*vars(sys.modules[package]), *homes})

    return getattr_, dir_
