"""SIGINT and SIGTERM held back while code that cannot take an exception runs Python code.

C code running Python code can drop the exception a signal handler raises there, or turn it
into another: LLVM's callbacks while numba loads a kernel only print it ("Exception ignored"),
polars' extension module initialising gives "TypeError: expected a message argument". Inside
``signals_deferred()`` a signal is only noted, and its own handler runs once the block is over,
in plain Python. (Blocking the signals would not do: another thread, e.g. one of polars' pool,
then takes them.)
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from types import FrameType
from typing import Any

STOPPING = (signal.SIGINT, signal.SIGTERM)

Handler = Callable[[int, FrameType | None], Any] | int | signal.Handlers


@contextmanager
def signals_deferred() -> Iterator[None]:
    """Within: SIGINT and SIGTERM are noted, not handled; on leaving (also by an exception),
    the handlers are back and the first signal noted is handed to its handler (its default
    action if it had none). Does nothing outside the main thread, the only one that runs
    Python's signal handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted: list[int] = []
    held: dict[int, Handler] = {}
    for number in STOPPING:
        handler = signal.getsignal(number)
        if handler is not None:  # None: set from C, cannot be put back
            held[number] = handler
    try:
        _install(dict.fromkeys(held, lambda number, _frame: noted.append(number)))
    except BaseException:  # a handler of a signal pending on the way in raised: it stands
        _install(held)
        raise
    try:
        yield
    finally:
        _install(held)  # may raise: a signal pending on the way out ran its own handler
        for number in noted[:1]:
            _hand_over(number, held[number])


def _install(handlers: Mapping[int, Handler]) -> None:
    """Set every handler. ``signal.signal`` first runs the handlers of pending signals; one
    that raises stops that call, so the call is made again and the exception raised once every
    handler is set (else one would be left noting forever)."""
    raised: BaseException | None = None
    for number, handler in handlers.items():
        while True:  # until the call gets through: each try runs a pending signal's handler
            try:
                signal.signal(number, handler)
                break
            except BaseException as error:
                raised = raised or error
    if raised is not None:
        raise raised


def _hand_over(number: int, handler: Handler) -> None:
    if callable(handler):
        handler(number, None)
    elif handler == signal.SIG_DFL:
        signal.raise_signal(number)
