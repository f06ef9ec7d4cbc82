"""How to run dflog again as a process of its own (a recorder's live view, a benchmark's
recorder): this Python, this package, whatever the command was started as."""

from __future__ import annotations

import sys


def dflog_command(*arguments: str) -> list[str]:
    """The command line of ``dflog ARGUMENTS...`` in a new process."""
    return [sys.executable, "-m", "dflog.app.cli", *arguments]
