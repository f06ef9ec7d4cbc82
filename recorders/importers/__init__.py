"""Importers: other formats' logs become dflog recordings.

``carmen`` reads CARMEN text logs (FLASER, ROBOTLASER1, ODOM, SONAR ... lines), ``ros2`` reads
ROS 2 MCAP bags. Both write through ``dflog.recording.writer.RecordingWriter(live=False)``,
so the same input gives the same bytes, and both return an ``ImportSummary``: what was read,
what was written, what was skipped and why, and the decisions the importer took on the
reader's behalf.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

MAX_LISTED_PROBLEMS = 20  # the summary lists this many malformed inputs, then only counts


@dataclass
class ImportSummary:
    """Counts of one import, for the command's report and for tests."""

    source: str
    read: Counter[str] = field(default_factory=Counter)  # input records by kind
    written: Counter[str] = field(default_factory=Counter)  # output messages by channel
    skipped: Counter[str] = field(default_factory=Counter)  # input records by reason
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
        lines.append("skipped: " + _counts(self.skipped))
        lines += [f"  {problem}" for problem in self.problems]
        if self.problem_count > len(self.problems):
            lines.append(f"  ... and {self.problem_count - len(self.problems)} more")
        lines += [f"note: {note}" for note in self.notes]
        return "\n".join(lines)


def _counts(counter: Counter[str]) -> str:
    return ", ".join(f"{count} {kind}" for kind, count in sorted(counter.items())) or "nothing"
