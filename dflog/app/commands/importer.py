"""Convert CARMEN logs or ROS 2 bags into dflog recordings.

  dflog import carmen LOG[.gz] --out REC.mcap [--rig RIG.toml]
  dflog import ros2 BAG.mcap --out REC.mcap [--map TOPIC=CHANNEL ...] [--rig RIG.toml]

The rig is built from the input (laser mount and SONAR ring of a CARMEN log, transforms and
sensor fields of a bag) unless --rig gives one. The summary says what was read, written and
skipped, and which decisions were taken (corrected poses, synthesised times, unmapped topics).
See docs/importers.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dflog.world.rig import load_rig


def configure(parser: argparse.ArgumentParser) -> None:
    formats = parser.add_subparsers(dest="format", required=True, metavar="FORMAT")
    carmen = formats.add_parser(
        "carmen", help="a CARMEN text log (FLASER, ROBOTLASER1, ODOM, SONAR ... lines)",
        description="Convert a CARMEN log (plain or gzip) into a recording.")
    carmen.add_argument("log", type=Path, help="the log, .log or .log.gz")
    ros2 = formats.add_parser(
        "ros2", help="a ROS 2 MCAP bag (LaserScan, Range, Odometry, PoseStamped, /tf)",
        description="Convert a ROS 2 MCAP bag into a recording.")
    ros2.add_argument("bag", type=Path, help="the bag, one .mcap file")
    ros2.add_argument("--map", action="append", default=[], metavar="TOPIC=CHANNEL",
                      help="import TOPIC as dflog CHANNEL, e.g. /base_scan=/scan or "
                           "/ultrasound/left=/sonar/left (repeatable; other topics are "
                           "matched by name and type)")
    ros2.add_argument("--base-frame", default="base_link",
                      help="the robot frame the sensor mounts are taken from (default "
                           "base_link)")
    for sub in (carmen, ros2):
        sub.add_argument("--out", type=Path, required=True, metavar="REC",
                         help="the recording to write (.mcap)")
        sub.add_argument("--rig", type=Path, help="use this rig instead of building one")
        sub.add_argument("--force", action="store_true", help="replace REC if it exists")


def run(args: argparse.Namespace) -> int:
    rig = load_rig(args.rig) if args.rig else None
    if args.format == "carmen":
        from recorders.importers.carmen import import_carmen

        summary = import_carmen(args.log, args.out, rig=rig, force=args.force)
    else:
        from recorders.importers.ros2 import import_ros2, parse_mapping

        summary = import_ros2(args.bag, args.out, parse_mapping(args.map), rig=rig,
                              base_frame=args.base_frame, force=args.force)
    print(summary.report())
    print(f"wrote {args.out}")
    return 0
