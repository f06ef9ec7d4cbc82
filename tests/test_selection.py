"""The selection every copying command shares: topics by name or glob, and a window of log time
(``dflog.recording.selection``), with the values a user types."""

from __future__ import annotations

import pytest

from dflog.errors import DflogError
from dflog.recording.selection import TimeBound, TimeWindow, TopicFilter, WindowRequest

TOPICS = ["/events", "/pose", "/pose/truth", "/scan", "/sonar/s1", "/sonar/s2", "/sonar/s10",
          "/tf", "/tf_static"]
FIRST = 1_704_186_000_000_000_000  # env1's first log time, 2024-01-02T09:00:00Z
LAST = FIRST + 120_679_899_381
SPAN = ("it spans 0..120.680 s (@1704186000..@1704186120.679899381, "
        "2024-01-02T09:00:00.000Z..2024-01-02T09:02:00.679Z)")


def kept(topics: TopicFilter) -> list[str]:
    return [topic for topic in TOPICS if topics.keeps(topic)]


def test_no_filter_keeps_every_topic() -> None:
    assert kept(TopicFilter()) == TOPICS
    assert not TopicFilter().given


def test_topics_take_exact_names_and_globs_and_exclude_drops_after() -> None:
    assert kept(TopicFilter(("/scan", "/pose"))) == ["/pose", "/scan"]
    assert kept(TopicFilter(("/sonar/*",))) == ["/sonar/s1", "/sonar/s2", "/sonar/s10"]
    assert kept(TopicFilter(("/sonar/s?",))) == ["/sonar/s1", "/sonar/s2"]
    assert kept(TopicFilter(("/sonar/s[12]",))) == ["/sonar/s1", "/sonar/s2"]
    assert kept(TopicFilter(("/tf*",))) == ["/tf", "/tf_static"]
    assert kept(TopicFilter(exclude=("/pose/*", "/events"))) == [
        "/pose", "/scan", "/sonar/s1", "/sonar/s2", "/sonar/s10", "/tf", "/tf_static"]
    assert kept(TopicFilter(("/sonar/*", "/scan"), ("/sonar/s1*",))) == ["/scan", "/sonar/s2"]
    assert kept(TopicFilter(("/SCAN",))) == []  # ROS names are case sensitive


@pytest.mark.parametrize(("topics", "error"), [
    (TopicFilter(("/scan", "/sonar/x*")), "--topics '/sonar/x*' matches no topic"),
    (TopicFilter(exclude=("/odom",)), "--exclude '/odom' matches no topic"),
])
def test_a_pattern_that_matches_nothing_is_refused_with_the_topics_there_are(
        topics: TopicFilter, error: str) -> None:
    with pytest.raises(DflogError) as refused:
        topics.check_matched(TOPICS, "bag.db3")
    assert str(refused.value) == f"bag.db3: {error}; it has {', '.join(sorted(TOPICS))}"


def test_a_filter_that_keeps_nothing_is_refused() -> None:
    with pytest.raises(DflogError, match=r"^log: --topics /scan with --exclude /s\* keeps no "
                                         r"topic; it has /pose, /scan$"):
        TopicFilter(("/scan",), ("/s*",)).check_matched(["/scan", "/pose"], "log")
    TopicFilter(("/scan",), ("/pose",)).check_matched(["/scan", "/pose"], "log")  # keeps /scan


@pytest.mark.parametrize(("text", "ns", "absolute"), [
    ("12.5", 12_500_000_000, False),
    ("0", 0, False),
    ("1e2", 100_000_000_000, False),
    ("0.000000001", 1, False),
    ("@1704186012.5", FIRST + 12_500_000_000, True),
    ("@1704186012.000000001", FIRST + 12_000_000_001, True),
    ("2024-01-02T09:00:12.5Z", FIRST + 12_500_000_000, True),
    ("2024-01-02T10:00:12.5+01:00", FIRST + 12_500_000_000, True),
    ("2024-01-02T09:00:12.123456789Z", FIRST + 12_123_456_789, True),  # beyond microseconds
    ("2024-01-02T09:00Z", FIRST, True),
])
def test_a_time_is_read_to_the_nanosecond(text: str, ns: int, absolute: bool) -> None:
    assert TimeBound.parse(text, "--start") == TimeBound(text, ns, absolute)


@pytest.mark.parametrize("text", ["", "soon", "12s", "-1", "nan", "inf", "@", "@-5", "@x",
                                  "2024-01-02T09:00:12", "2024-13-02T09:00:12Z", "12:30"])
def test_a_malformed_time_is_refused_naming_the_option(text: str) -> None:
    with pytest.raises(DflogError) as refused:
        TimeBound.parse(text, "--end")
    assert str(refused.value) == (
        f"--end {text!r}: expected SECONDS from the start of the input (12.5), @UNIX_SECONDS "
        "(@1704186012.5) or an ISO-8601 time with its zone (2024-01-02T09:00:12.5Z)")


def test_a_window_counts_seconds_from_the_first_message_start_in_end_out() -> None:
    window = WindowRequest.parse("10", "@1704186060.5").resolve(FIRST, LAST, "r.mcap")
    assert window == TimeWindow(FIRST + 10_000_000_000, FIRST + 60_500_000_000)
    assert window.contains(FIRST + 10_000_000_000)
    assert not window.contains(FIRST + 9_999_999_999)
    assert window.contains(FIRST + 60_499_999_999)
    assert not window.contains(FIRST + 60_500_000_000)


def test_a_missing_bound_is_open() -> None:
    assert not WindowRequest().given
    window = WindowRequest.parse(None, "30").resolve(FIRST, LAST, "r.mcap")
    assert window == TimeWindow(None, FIRST + 30_000_000_000)
    assert window.contains(0) and not window.contains(FIRST + 30_000_000_000)
    assert WindowRequest.parse("120.679899381", None).resolve(FIRST, LAST, "r") == \
        TimeWindow(LAST, None)  # starting at the last message keeps it
    assert WindowRequest.parse(None, "200").resolve(FIRST, LAST, "r") == \
        TimeWindow(None, FIRST + 200_000_000_000)  # an end past the last message cuts nothing


@pytest.mark.parametrize(("start", "end", "error"), [
    ("20", "10", "--start 20 is not before --end 10 (20.000 s >= 10.000 s)"),
    ("@1704186030", "30", "--start @1704186030 is not before --end 30 (30.000 s >= 30.000 s)"),
    ("130", None, "--start 130 (130.000 s) is after the last message"),
    (None, "@1704186000", "--end @1704186000 (0.000 s) is not after the first message"),
    (None, "2023-01-01T00:00:00Z", "--end 2023-01-01T00:00:00Z (-31654800.000 s) is not after "
                                   "the first message"),
])
def test_a_window_outside_the_recording_or_turned_round_is_refused_with_its_span(
        start: str | None, end: str | None, error: str) -> None:
    with pytest.raises(DflogError) as refused:
        WindowRequest.parse(start, end).resolve(FIRST, LAST, "r.mcap")
    assert str(refused.value) == f"r.mcap: {error}; {SPAN}"
