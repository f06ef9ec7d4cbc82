"""The contract of a recording: default topic names (the rig's defaults), schema names,
metadata and attachment names, and the events producers write and consumers parse.

Producers (simulator, drivers, importers) build events with the functions here and consumers
(the build, the view, ``dflog info``) parse them here, so both sides agree by construction.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from dflog.world.rig import (
    DEFAULT_LASER_TOPIC,
    DEFAULT_POSE_TOPIC,
    SONAR_TOPIC_PREFIX,
    default_sonar_topic,
)

SCAN = DEFAULT_LASER_TOPIC
POSE = DEFAULT_POSE_TOPIC
TRUE_POSE = "/pose/truth"
TF_STATIC = "/tf_static"
# The robot's pose as a transform, pose frame -> the rig's base frame, one per pose of the
# channel the analysis maps with, so that players chain every reading into the pose's frame.
TF = "/tf"
EVENTS = "/events"
SONAR_PREFIX = SONAR_TOPIC_PREFIX
GRID_PREFIX = "/grid/"

RANGE_SCHEMA = "sensor_msgs/msg/Range"
SCAN_SCHEMA = "sensor_msgs/msg/LaserScan"
POSE_SCHEMA = "geometry_msgs/msg/PoseStamped"
TF_SCHEMA = "tf2_msgs/msg/TFMessage"

RIG_METADATA = "dflog.rig"          # {"toml": the rig file's text}
SESSION_METADATA = "dflog.session"  # str -> str: environment, seed, source, ...
IMPORT_METADATA = "dflog.import"    # str -> str: an importer's counts (ImportSummary.metadata)
CUT_METADATA = "dflog.cut"          # str -> str: the source and selection of a `dflog cut`
RIG_ATTACHMENT = "rig.toml"
BLUEPRINT_ATTACHMENT = "blueprint.toml"

# Event names (the ``name`` of an rcl_interfaces/Log on /events).
STATION_EVENT = "dflog.station"    # "begin <k>" / "end <k>" around stop-and-go station k
RECORDER_EVENT = "dflog.recorder"  # the session recorder: start, stop and why
IMPORT_EVENT = "dflog.import"      # a decision an importer took on the reader's behalf
DRIVER_EVENT_PREFIX = "dflog.driver."

_STATION_TEXT = re.compile(r"(begin|end) (\d+)")


def sonar_topic(name: str) -> str:
    """``/sonar/<name>``, the channel of one sonar of the ring (the rig's default)."""
    return default_sonar_topic(name)


def grid_topic(name: str) -> str:
    """``/grid/<name>``, a rebuilt grid in a derived recording."""
    return f"{GRID_PREFIX}{name}"


def driver_event(source: str) -> str:
    """``dflog.driver.<source>``: checksum errors, resyncs, reconnects of one device."""
    return f"{DRIVER_EVENT_PREFIX}{source}"


@dataclass(frozen=True)
class StationMark:
    """One edge of stop-and-go station ``index``: ``begin`` (True) or end."""

    index: int
    begin: bool

    def text(self) -> str:
        """The event's msg: ``begin <k>`` or ``end <k>``."""
        return f"{'begin' if self.begin else 'end'} {self.index}"


def station_begin(index: int) -> str:
    """The msg of the event that opens station ``index``."""
    return StationMark(index, True).text()


def station_end(index: int) -> str:
    """The msg of the event that closes station ``index``."""
    return StationMark(index, False).text()


def parse_station(name: str, msg: str) -> StationMark | None:
    """The station edge an event marks, or None for any other event (or other station text,
    such as an operator note)."""
    if name != STATION_EVENT:
        return None
    match = _STATION_TEXT.fullmatch(msg.strip())
    if match is None:
        return None
    return StationMark(int(match.group(2)), match.group(1) == "begin")
