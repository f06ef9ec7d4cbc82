"""--topics, --exclude, --start and --end: the selection options every command that copies
messages shares (``dflog cut``, ``dflog import``), read into ``dflog.recording.selection``'s
types. Values are checked when the command runs, not by argparse, so a malformed time is one
line naming the option like every other refusal."""

from __future__ import annotations

import argparse

from dflog.recording.selection import TopicFilter, WindowRequest


def add_selection_options(parser: argparse.ArgumentParser, what: str = "input") -> None:
    """Add the four options; ``what`` names what the times count from ("recording", ...)."""
    group = parser.add_argument_group("selection", (
        "topics: exact names or shell globs, quoted ('/sonar/*')\n"
        f"times: SECONDS from the {what}'s first message (12.5), @UNIX_SECONDS\n"
        "(@1704186012.5) or ISO-8601 with its zone (2024-01-02T09:00:12.5Z);\n"
        "the window keeps start <= log time < end"))
    group.add_argument("--topics", nargs="+", action="extend", default=[], metavar="TOPIC",
                       help="keep only these topics (default: all)")
    group.add_argument("--exclude", nargs="+", action="extend", default=[], metavar="TOPIC",
                       help="drop these topics (after --topics)")
    group.add_argument("--start", metavar="TIME",
                       help=f"keep messages logged at or after TIME (default: the {what}'s "
                            "first message)")
    group.add_argument("--end", metavar="TIME",
                       help=f"keep messages logged before TIME (default: to the {what}'s end)")


def selection_from_args(args: argparse.Namespace) -> tuple[TopicFilter, WindowRequest]:
    """The topic filter and the window the options ask for (DflogError for a malformed time)."""
    return (TopicFilter(tuple(args.topics), tuple(args.exclude)),
            WindowRequest.parse(args.start, args.end))
