"""Convert CARMEN logs, ROS bags or text tables into dflog recordings.

  dflog import carmen LOG[.gz] --out REC.mcap [--rig RIG.toml]
  dflog import rosbag BAG --out REC.mcap [--map TOPIC=CHANNEL ...] [--rig RIG.toml]
  dflog import table MAPPING.toml --out REC.mcap

BAG is a ROS 1 .bag file, a ROS 2 bag folder (sqlite3 .db3 or MCAP) or one .mcap file;
`dflog import ros2` is the same command. The rig is built from the input (laser mount and SONAR
ring of a CARMEN log, transforms and sensor fields of a bag, the mapping of a table) unless --rig
gives one. The summary says what was read, written, repaired and skipped, and which decisions
were taken (corrected poses, synthesised times, unmapped topics). See docs/importers.md and, for
the table mapping, docs/rig.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dflog.world.rig import load_rig

BAG_HELP = ("a ROS 1 .bag or ROS 2 bag (db3 or MCAP): LaserScan, Range, PointCloud, "
            "SonarArray, poses (Odometry, AMCL, PoseStamped, Pose2D), /tf")


def configure(parser: argparse.ArgumentParser) -> None:
    formats = parser.add_subparsers(dest="format", required=True, metavar="FORMAT")
    carmen = formats.add_parser(
        "carmen", help="a CARMEN text log (FLASER, ROBOTLASER1, ODOM, SONAR ... lines)",
        description="Convert a CARMEN log (plain or gzip) into a recording.")
    carmen.add_argument("log", type=Path, help="the log, .log or .log.gz")
    bags = [formats.add_parser(name, help=BAG_HELP if name == "rosbag" else "= rosbag",
                               description="Convert a ROS 1 or ROS 2 bag into a recording.")
            for name in ("rosbag", "ros2")]
    for bag in bags:
        bag.add_argument("bag", type=Path,
                         help="a .bag file, a ROS 2 bag folder, or one .mcap or .db3 file")
        bag.add_argument("--map", action="append", default=[], metavar="TOPIC=CHANNEL",
                         help="import TOPIC as dflog CHANNEL, e.g. /base_scan=/scan, "
                              "/ultrasound/left=/sonar/left or /RosAria/sonar=/sonar (a "
                              "PointCloud ring; repeatable; other topics are matched by name "
                              "and type)")
        bag.add_argument("--base-frame", default="base_link",
                         help="the robot frame the sensor mounts are taken from (default "
                              "base_link)")
        bag.add_argument("--pose-from-tf", metavar="FRAME",
                         help="/pose is the base frame's pose in FRAME (map or odom) through "
                              "the bag's /tf, the pose topics become /pose/<name> (without "
                              "it, /tf gives /pose only to a bag without a pose topic)")
    table = formats.add_parser(
        "table", help="a text log described by a TOML mapping (docs/rig.md)",
        description="Convert a text sonar/pose log into a recording, as MAPPING.toml says.")
    table.add_argument("mapping", type=Path, help="the mapping, .toml")
    for sub in (carmen, *bags, table):
        sub.add_argument("--out", type=Path, required=True, metavar="REC",
                         help="the recording to write (.mcap)")
        if sub is not table:
            sub.add_argument("--rig", type=Path, help="use this rig (a file, or a built-in rig's "
                                                       "name: dflog rigs) instead of building one")
        sub.add_argument("--force", action="store_true", help="replace REC if it exists")


def run(args: argparse.Namespace) -> int:
    if args.format == "table":
        from recorders.importers.table import import_table

        summary = import_table(args.mapping, args.out, force=args.force)
    elif args.format == "carmen":
        from recorders.importers.carmen import import_carmen

        rig = load_rig(args.rig) if args.rig else None
        summary = import_carmen(args.log, args.out, rig=rig, force=args.force)
    else:
        from recorders.importers.rosbag import import_rosbag, parse_mapping

        rig = load_rig(args.rig) if args.rig else None
        summary = import_rosbag(args.bag, args.out, parse_mapping(args.map), rig=rig,
                                base_frame=args.base_frame, force=args.force,
                                pose_from_tf=args.pose_from_tf)
    print(summary.report())
    print(f"wrote {args.out}")
    return 0
