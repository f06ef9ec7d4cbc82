"""Importers: other formats' logs become dflog recordings.

``carmen`` reads CARMEN text logs (FLASER, ROBOTLASER1, ODOM, SONAR ... lines), ``rosbag`` ROS 1
and ROS 2 bags, ``table`` text logs through a TOML mapping. All write through
``dflog.recording.writer.RecordingWriter(live=False)``, so the same input gives the same bytes,
in chunks of up to a minute or 1 MiB (the log is complete: no crash can cut it), and all return an
``ImportSummary``: what was read, what was written, what was repaired, what was skipped and why,
and the decisions the importer took on the reader's behalf. The summary's
counts are also stored in the recording (metadata ``dflog.import``) for ``dflog info``.

Every importer takes the selection ``dflog cut`` takes (``topics``: ``--topics`` /
``--exclude``; ``window``: ``--start`` / ``--end``, from the input's first message) and keeps
what it says through ``ImportSelection``, which counts each message it leaves out as skipped.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from dflog.errors import DflogError
from dflog.recording.selection import TimeWindow, TopicFilter, WindowRequest

if TYPE_CHECKING:  # the package stays light: ``formats`` is read when the command line parses
    from dflog.recording.messages import Message

MAX_LISTED_PROBLEMS = 20  # the summary lists this many malformed inputs, then only counts
OUTSIDE_WINDOW = "messages outside --start/--end"
Timed = tuple[str, "Message", int]  # topic, message, log time (ns)


@dataclass
class ImportSummary:
    """Counts of one import, for the command's report and for tests."""

    source: str
    read: Counter[str] = field(default_factory=Counter)  # input records by kind
    written: Counter[str] = field(default_factory=Counter)  # output messages by channel
    skipped: Counter[str] = field(default_factory=Counter)  # input records by reason
    repaired: Counter[str] = field(default_factory=Counter)  # records changed, by what was done
    problems: list[str] = field(default_factory=list)  # malformed inputs, "where: what"
    notes: list[str] = field(default_factory=list)  # decisions taken, one sentence each
    problem_count: int = 0  # malformed inputs, listed or not

    def skip(self, reason: str, problem: str | None = None) -> None:
        """Count one skipped record; ``problem`` (where and what) is listed for malformed ones."""
        self.skipped[reason] += 1
        if problem is not None:
            self.problem_count += 1
            if len(self.problems) < MAX_LISTED_PROBLEMS:
                self.problems.append(problem)

    def report(self) -> str:
        """The summary as text, one fact per line."""
        lines = [f"imported {self.source}"]
        lines.append("read: " + _counts(self.read))
        lines.append("written: " + _counts(self.written))
        lines.append("repaired: " + _counts(self.repaired))
        lines.append("skipped: " + _counts(self.skipped))
        lines += [f"  {problem}" for problem in self.problems]
        if self.problem_count > len(self.problems):
            lines.append(f"  ... and {self.problem_count - len(self.problems)} more")
        lines += [f"note: {note}" for note in self.notes]
        return "\n".join(lines)

    def metadata(self) -> dict[str, str]:
        """The counts as the string map of the recording's ``dflog.import`` metadata:
        ``source``, ``read.<kind>``, ``written.<channel>``, ``repaired.<what>``,
        ``skipped.<reason>``, ``problems`` and ``notes`` (counts as decimal text)."""
        values = {"source": self.source, "problems": str(self.problem_count),
                  "notes": str(len(self.notes))}
        for prefix, counter in (("read", self.read), ("written", self.written),
                                ("repaired", self.repaired), ("skipped", self.skipped)):
            values |= {f"{prefix}.{kind}": str(count) for kind, count in sorted(counter.items())}
        return values


def _counts(counter: Counter[str]) -> str:
    return ", ".join(f"{count} {kind}" for kind, count in sorted(counter.items())) or "nothing"


def dropped_topic(topic: str) -> str:
    """The skip reason of the messages on a topic ``--topics`` / ``--exclude`` leave out."""
    return f"messages on {topic} (dropped by --topics/--exclude)"


@dataclass(frozen=True)
class ImportSelection:
    """What an import keeps: messages on topics ``topics`` keeps, logged inside ``window``.
    ``first_ns`` is the input's first message, which relative times count from."""

    topics: TopicFilter
    window: TimeWindow
    first_ns: int
    summary: ImportSummary
    kept_topics: tuple[str, ...] = ()  # of the input's, for the refusal of an empty import

    @classmethod
    def resolve(cls, topics: TopicFilter, window: WindowRequest, available: Iterable[str],
                first_ns: int, last_ns: int, source: str,
                summary: ImportSummary) -> ImportSelection:
        """The selection for an input whose topics are ``available`` and whose messages span
        ``first_ns`` .. ``last_ns`` (log times, inclusive); refuses, in one line naming
        ``source``, a pattern that matches none of them and a window outside the span. A
        selection that is given is noted in ``summary`` (and so on ``/events``)."""
        names = sorted(set(available))
        topics.check_matched(names, source)
        kept = tuple(name for name in names if topics.keeps(name))
        selection = cls(topics, window.resolve(first_ns, last_ns, source), first_ns, summary,
                        kept)
        if topics.given or window.given:
            summary.notes.append(f"selection: {', '.join(kept)}; log times "
                                 f"{selection.window_text()}")
        return selection

    def window_text(self) -> str:
        """The window in seconds from the input's start, e.g. ``2.000..5.000 s``."""
        def seconds(ns: int | None, default: str) -> str:
            return default if ns is None else f"{(ns - self.first_ns) / 1e9:.3f}"

        return (f"{seconds(self.window.start_ns, 'start')}..{seconds(self.window.end_ns, 'end')}"
                " s from the input's start (start included, end excluded)")

    def opening(self, default_ns: int) -> int:
        """The log time of what precedes the first message (``/tf_static``, the notes): the
        window's start when ``--start`` cuts into the input (as ``dflog cut`` carries latched
        messages there), else ``default_ns``, the importer's own."""
        start = self.window.start_ns
        return start if start is not None and start > self.first_ns else default_ns

    def keeps(self, topic: str, log_time_ns: int) -> bool:
        """Whether the message goes in; one left out is counted as skipped, under its topic
        when the topic filter drops it, else as outside the window."""
        if not self.topics.keeps(topic):
            self.summary.skipped[dropped_topic(topic)] += 1
            return False
        if not self.window.contains(log_time_ns):
            self.summary.skipped[OUTSIDE_WINDOW] += 1
            return False
        return True

    def kept(self, messages: Iterable[Timed], source: str) -> tuple[Timed, Iterator[Timed]]:
        """The first kept message of ``messages`` ((topic, message, log time) in log-time
        order) and an iterator over the kept ones after it: the first is known before the
        output is opened, to stamp what precedes it (``/tf_static``, the notes). Refuses a
        selection that keeps no message, in one line naming ``source``."""
        kept = (item for item in messages if self.keeps(item[0], item[2]))
        first = next(kept, None)
        if first is None:
            raise self.nothing_kept(source)
        return first, kept

    def nothing_kept(self, source: str) -> DflogError:
        """The refusal of a selection that keeps no message of ``source``."""
        return DflogError(f"{source}: the import keeps no message: no message of "
                          f"{', '.join(self.kept_topics) or 'any topic'} is logged in "
                          f"{self.window_text()}")
