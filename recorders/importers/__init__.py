"""Importers: other formats' logs become dflog recordings.

``carmen`` reads CARMEN text logs (FLASER, ROBOTLASER1, ODOM, SONAR ... lines), ``rosbag`` ROS 1
and ROS 2 bags, ``table`` text logs through a TOML mapping. All write through
``dflog.recording.writer.RecordingWriter(live=False)``, so the same input gives the same bytes,
in chunks of up to a minute or 1 MiB (the log is complete: no crash can cut it), and all return an
``ImportSummary``: what was read, what was written, what was repaired, what was skipped and why,
and the decisions the importer took on the reader's behalf. The summary's
counts are also stored in the recording (metadata ``dflog.import``) for ``dflog info``.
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
