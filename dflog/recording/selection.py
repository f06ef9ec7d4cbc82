"""What part of a log to keep: topics by name or glob, and a window of log time.

Every producer that copies messages (``dflog cut``, the importers) selects the same way, so
``--topics``, ``--exclude``, ``--start`` and ``--end`` mean one thing everywhere:

- ``TopicFilter``: keep the topics ``--topics`` names (all when it is not given), then drop
  those ``--exclude`` names. A pattern is an exact name or a shell glob (``fnmatch``, case
  sensitive: ``/sonar/*``, ``/sonar/s[1-3]``); a pattern that matches no topic of the input is
  refused, so a typing mistake never silently yields a file without the topic.
- ``WindowRequest``: the window as typed, each bound ``SECONDS`` from the start of the input
  (its first message), ``@UNIX_SECONDS`` or an ISO-8601 time with a zone. ``resolve`` turns it
  into a ``TimeWindow`` of absolute nanoseconds against the input's span, and refuses a window
  that holds no part of it or ends before it starts.

A window keeps ``start <= log_time < end``, as ``Recording``'s time ranges do; a missing bound
is open.
"""

from __future__ import annotations

import datetime as dt
import fnmatch
import re
from collections.abc import Iterable
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation

from dflog.errors import DflogError

TIME_SYNTAX = ("SECONDS from the start of the input (12.5), @UNIX_SECONDS (@1704186012.5) or an "
               "ISO-8601 time with its zone (2024-01-02T09:00:12.5Z)")
_NS_PER_S = 1_000_000_000
# the fraction is read apart, to the nanosecond (datetime keeps microseconds)
_ISO = re.compile(r"(?P<base>\d{4}-\d\d-\d\d[T ]\d\d:\d\d(:\d\d)?)(?P<fraction>\.\d+)?"
                  r"(?P<zone>Z|[+-]\d\d(:?\d\d)?)", re.IGNORECASE)


@dataclass(frozen=True)
class TopicFilter:
    """Topics to take (``topics``, empty: all) and to drop (``exclude``), names or globs."""

    topics: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ()

    @property
    def given(self) -> bool:
        """Whether it selects anything at all (an importer can skip the work otherwise)."""
        return bool(self.topics or self.exclude)

    def keeps(self, topic: str) -> bool:
        """Whether ``topic`` passes: named by ``topics`` (or no ``topics``), not by ``exclude``."""
        taken = not self.topics or any(_matches(topic, p) for p in self.topics)
        return taken and not any(_matches(topic, p) for p in self.exclude)

    def check_matched(self, available: Iterable[str], source: str) -> None:
        """Refuse a pattern that matches none of ``available`` (the topics of ``source``), and a
        filter that keeps none of them, in one line listing the topics there are."""
        names = sorted(set(available))
        listed = ", ".join(names) or "no topics"
        for option, patterns in (("--topics", self.topics), ("--exclude", self.exclude)):
            for pattern in patterns:
                if not any(_matches(name, pattern) for name in names):
                    raise DflogError(f"{source}: {option} {pattern!r} matches no topic; it has "
                                     f"{listed}")
        if names and not any(self.keeps(name) for name in names):
            raise DflogError(f"{source}: --topics {' '.join(self.topics) or '(all)'} with "
                             f"--exclude {' '.join(self.exclude)} keeps no topic; it has {listed}")


def _matches(topic: str, pattern: str) -> bool:
    return topic == pattern or fnmatch.fnmatchcase(topic, pattern)


@dataclass(frozen=True)
class TimeBound:
    """One bound as typed: ``ns`` from the input's start, or since the Unix epoch."""

    text: str
    ns: int
    absolute: bool

    @classmethod
    def parse(cls, text: str, option: str) -> TimeBound:
        """Read ``text`` (see ``TIME_SYNTAX``) to the nanosecond; DflogError naming ``option``
        when it is none of the three forms."""
        given = text.strip()
        iso = _ISO.fullmatch(given)
        if given.startswith("@"):
            ns = _seconds(given[1:])
        elif iso is not None:
            ns = _iso_ns(iso)
        else:
            ns = _seconds(given)
            if ns is not None:
                return cls(text, ns, absolute=False)
        if ns is not None:
            return cls(text, ns, absolute=True)
        raise DflogError(f"{option} {text!r}: expected {TIME_SYNTAX}")

    def resolve(self, origin_ns: int) -> int:
        """The bound in ns since the Unix epoch, for an input whose first message is at
        ``origin_ns``."""
        return self.ns if self.absolute else origin_ns + self.ns


def _iso_ns(found: re.Match[str]) -> int | None:
    """ns since the Unix epoch of an ISO-8601 match of ``_ISO`` (None: no such date)."""
    zone = found["zone"].upper()
    try:
        moment = dt.datetime.fromisoformat(found["base"] + ("+00:00" if zone == "Z" else zone))
    except ValueError:
        return None
    since = moment - dt.datetime(1970, 1, 1, tzinfo=dt.UTC)
    fraction = Decimal(found["fraction"] or "0")
    ns = (since.days * 86_400 + since.seconds) * _NS_PER_S \
        + int((fraction * _NS_PER_S).to_integral_value())
    return ns if ns >= 0 else None


def _seconds(text: str) -> int | None:
    """Whole nanoseconds of a finite, non-negative decimal number of seconds within an MCAP
    log time (an unsigned 64-bit count of ns: 584 years), else None."""
    try:
        seconds = Decimal(text)
    except InvalidOperation:
        return None
    if not seconds.is_finite() or seconds < 0 or seconds * _NS_PER_S >= 2**64:
        return None
    return int((seconds * _NS_PER_S).to_integral_value())


@dataclass(frozen=True)
class TimeWindow:
    """Absolute log times to keep: ``start_ns <= t < end_ns`` (``None``: open)."""

    start_ns: int | None = None
    end_ns: int | None = None

    def contains(self, log_time_ns: int) -> bool:
        """Whether a message logged at ``log_time_ns`` is inside the window."""
        return ((self.start_ns is None or log_time_ns >= self.start_ns)
                and (self.end_ns is None or log_time_ns < self.end_ns))


@dataclass(frozen=True)
class WindowRequest:
    """``--start`` and ``--end`` as typed, before the input's span is known."""

    start: TimeBound | None = None
    end: TimeBound | None = None

    @classmethod
    def parse(cls, start: str | None, end: str | None) -> WindowRequest:
        """Read ``--start`` and ``--end`` (either may be missing); a malformed one is a
        DflogError naming it."""
        return cls(None if start is None else TimeBound.parse(start, "--start"),
                   None if end is None else TimeBound.parse(end, "--end"))

    @property
    def given(self) -> bool:
        """Whether it bounds anything (an importer can skip the work otherwise)."""
        return self.start is not None or self.end is not None

    def resolve(self, first_ns: int, last_ns: int, source: str) -> TimeWindow:
        """The window in absolute ns for ``source``, whose messages span ``first_ns`` ..
        ``last_ns`` (log times, both inclusive). Refuses, in one line giving that span, a start
        not before the end and a window that holds no part of the span."""
        span = _describe_span(first_ns, last_ns)
        start = end = None
        if self.start is not None:
            start = self.start.resolve(first_ns)
            if start > last_ns:
                raise DflogError(f"{source}: --start {self.start.text} "
                                 f"({_relative(start, first_ns)}) is after the last message; "
                                 f"{span}")
        if self.end is not None:
            end = self.end.resolve(first_ns)
            if end <= first_ns:
                raise DflogError(f"{source}: --end {self.end.text} ({_relative(end, first_ns)}) "
                                 f"is not after the first message; {span}")
            if start is not None and start >= end:
                raise DflogError(f"{source}: --start {self.start.text} is not before --end "
                                 f"{self.end.text} ({_relative(start, first_ns)} >= "
                                 f"{_relative(end, first_ns)}); {span}")
        return TimeWindow(start, end)


EVERY_TOPIC = TopicFilter()  # no --topics, no --exclude
WHOLE_LOG = WindowRequest()  # no --start, no --end


def _relative(ns: int, first_ns: int) -> str:
    return f"{(ns - first_ns) / _NS_PER_S:.3f} s"


def _describe_span(first_ns: int, last_ns: int) -> str:
    """"it spans 0..120.680 s (@A..@B, ISO..ISO)": both ways a bound may be typed."""
    def iso(ns: int) -> str:
        moment = dt.datetime.fromtimestamp(ns // 1000 / 1e6, dt.UTC)
        return moment.isoformat(timespec="milliseconds").replace("+00:00", "Z")

    return (f"it spans 0..{(last_ns - first_ns) / _NS_PER_S:.3f} s (@{_unix(first_ns)}.."
            f"@{_unix(last_ns)}, {iso(first_ns)}..{iso(last_ns)})")


def _unix(ns: int) -> str:
    """Unix seconds to the nanosecond, without trailing zeros (``@`` reads it back exactly)."""
    whole, fraction = divmod(ns, _NS_PER_S)
    return f"{whole}.{fraction:09d}".rstrip("0").rstrip(".")
