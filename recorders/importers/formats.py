"""The formats ``dflog import`` reads, one registration each: a new importer is its module
(``import_xxx(source, out, ..., topics=, window=) -> ImportSummary``) plus one ``register``
call here giving its sub-command, its own arguments and how the command's options reach it.

This module is light (argparse and dataclasses): the command line builds every format's
sub-parser from it without loading an importer; each ``run`` loads its importer when it runs.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dflog.recording.selection import TopicFilter, WindowRequest
    from dflog.world.rig import Rig
    from recorders.importers import ImportSummary


@dataclass(frozen=True)
class ImportRequest:
    """What every import is asked for, whatever the format: the output, whether it may be
    replaced, the rig that replaces the input's own (None: build it from the input), and the
    selection (``--topics``/``--exclude``, ``--start``/``--end``)."""

    out: Path
    force: bool
    rig: Rig | None
    topics: TopicFilter
    window: WindowRequest


@dataclass(frozen=True)
class ImportFormat:
    """One input format: ``dflog import NAME`` (and its ``aliases``).

    ``add_arguments`` adds the format's own arguments (its input first); ``run`` imports from
    the parsed arguments and the shared ``ImportRequest``. ``selection_help`` says what
    ``--topics`` matches for this format; ``takes_rig`` whether ``--rig`` replaces the rig the
    input gives.
    """

    name: str
    help: str
    description: str
    selection_help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace, ImportRequest], ImportSummary]
    aliases: tuple[str, ...] = ()
    takes_rig: bool = True


FORMATS: dict[str, ImportFormat] = {}


def register(format_: ImportFormat) -> ImportFormat:
    """Add a format to ``dflog import`` (a name taken already is refused)."""
    for name in (format_.name, *format_.aliases):
        if name in FORMATS or any(name in f.aliases for f in FORMATS.values()):
            raise ValueError(f"import format {name!r} is registered already")
    FORMATS[format_.name] = format_
    return format_


# -- CARMEN ------------------------------------------------------------------------------------


def _carmen_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="the log, .log or .log.gz")


def _run_carmen(args: argparse.Namespace, request: ImportRequest) -> ImportSummary:
    from recorders.importers.carmen import import_carmen

    return import_carmen(args.log, request.out, rig=request.rig, force=request.force,
                         topics=request.topics, window=request.window)


register(ImportFormat(
    name="carmen", help="a CARMEN text log (FLASER, ROBOTLASER1, ODOM, SONAR ... lines)",
    description="Convert a CARMEN log (plain or gzip) into a recording.",
    selection_help="--topics and --exclude match the channels the import makes: /scan (and "
                   "/scan/rear), /pose, /tf, /tf_static, /events, the ring's /sonar/s1 ... "
                   "with SONAR lines, /pose/truth with TRUEPOS lines.",
    add_arguments=_carmen_arguments, run=_run_carmen))


# -- ROS bags ----------------------------------------------------------------------------------


def _bag_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path,
                        help="a .bag file, a ROS 2 bag folder, or one .mcap or .db3 file")
    parser.add_argument("--map", action="append", default=[], metavar="TOPIC=CHANNEL",
                        help="import TOPIC as dflog CHANNEL, e.g. /base_scan=/scan, "
                             "/ultrasound/left=/sonar/left or /RosAria/sonar=/sonar (a "
                             "PointCloud ring; repeatable; other topics are matched by name and "
                             "type)")
    parser.add_argument("--base-frame", default="base_link",
                        help="the robot frame the sensor mounts are taken from (default "
                             "base_link)")
    parser.add_argument("--pose-from-tf", metavar="FRAME",
                        help="/pose is the base frame's pose in FRAME (map or odom) through the "
                             "bag's /tf, the pose topics become /pose/<name> (without it, /tf "
                             "gives /pose only to a bag without a pose topic)")


def _run_bag(args: argparse.Namespace, request: ImportRequest) -> ImportSummary:
    from recorders.importers.rosbag import import_rosbag, parse_mapping

    return import_rosbag(args.bag, request.out, parse_mapping(args.map), rig=request.rig,
                         base_frame=args.base_frame, force=request.force,
                         pose_from_tf=args.pose_from_tf, topics=request.topics,
                         window=request.window)


register(ImportFormat(
    name="rosbag", aliases=("ros2",),
    help="a ROS 1 .bag or ROS 2 bag (db3 or MCAP): LaserScan, Range, PointCloud, SonarArray, "
         "poses (Odometry, AMCL, PoseStamped, Pose2D), /tf",
    description="Convert a ROS 1 or ROS 2 bag into a recording.",
    selection_help="--topics and --exclude match the bag's topics (as ros2 bag info or rosbag "
                   "info lists them). A transform topic they drop still places the sensors and "
                   "gives the /tf chain's /pose: a dropped /tf is not copied (the poses then "
                   "drive /tf), a dropped /tf_static leaves the recording without one (its rig "
                   "keeps the mounts).",
    add_arguments=_bag_arguments, run=_run_bag))


# -- text tables -------------------------------------------------------------------------------


def _table_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mapping", type=Path, help="the mapping, .toml")


def _run_table(args: argparse.Namespace, request: ImportRequest) -> ImportSummary:
    from recorders.importers.table import import_table

    return import_table(args.mapping, request.out, force=request.force, topics=request.topics,
                        window=request.window)


register(ImportFormat(
    name="table", help="a text log described by a TOML mapping (docs/rig.md)",
    description="Convert a text sonar/pose log into a recording, as MAPPING.toml says.",
    selection_help="--topics and --exclude match the channels the import makes: each sonar's "
                   "/sonar/<name>, /pose and /tf when there are poses, /tf_static, /events.",
    add_arguments=_table_arguments, run=_run_table, takes_rig=False))
