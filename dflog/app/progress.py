"""The progress bar every long command shows on stderr: drawn only on a terminal, started at
the first step (so a refusal before any work stays one line), and the point where a Ctrl-C
that C code dropped on the way is raised again (``interrupts.raise_noted``)."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from dflog.app import interrupts

Step = Callable[[int, int], None]  # (done, total)


@contextmanager
def progress_bar(doing: str, units: str, remaining: bool = True) -> Iterator[Step]:
    """``step(done, total)`` for a bar "DOING [bar] done/total UNITS [time left]". Where
    stderr is no terminal (a script, a pipe, a batch) nothing is drawn and rich is not even
    imported (a tenth of a second of a cold build: docs/architecture.md, "Cold start")."""
    if not (sys.stderr.isatty() or os.environ.get("FORCE_TERMINAL")):
        yield lambda done, total: interrupts.raise_noted()
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    columns = [TextColumn(doing), BarColumn(), MofNCompleteColumn(), TextColumn(units)]
    console = Console(stderr=True)
    bar = Progress(*columns, *([TimeRemainingColumn()] if remaining else []), console=console,
                   transient=True, disable=not console.is_terminal)
    tasks = []

    def step(done: int, total: int) -> None:
        interrupts.raise_noted()  # a Ctrl-C dropped on the way stops the command here
        if not tasks:
            bar.start()
            tasks.append(bar.add_task(doing, total=total))
        bar.update(tasks[0], completed=done, total=total)

    try:
        yield step
    finally:
        bar.stop()
