"""Convert CARMEN logs, ROS bags or text tables into dflog recordings.

  dflog import carmen LOG[.gz] --out REC.mcap [--rig RIG.toml]
  dflog import rosbag BAG --out REC.mcap [--map TOPIC=CHANNEL ...] [--rig RIG.toml]
  dflog import table MAPPING.toml --out REC.mcap
  each with [--topics T ...] [--exclude T ...] [--start TIME] [--end TIME]

BAG is a ROS 1 .bag file, a ROS 2 bag folder (sqlite3 .db3 or MCAP) or one .mcap file;
`dflog import ros2` is the same command. The rig is built from the input (laser mount and SONAR
ring of a CARMEN log, transforms and sensor fields of a bag, the mapping of a table) unless --rig
gives one. The summary says what was read, written, repaired and skipped, and which decisions
were taken (corrected poses, synthesised times, unmapped topics). See docs/importers.md and, for
the table mapping, docs/rig.md.

--topics / --exclude and --start / --end select what is imported, as `dflog cut` does: for a
bag, among the bag's topics (its transform topics still place the sensors; a dropped /tf is
only not copied); for a CARMEN log or a table, among the channels the import makes (/scan,
/sonar/s1, /pose, /tf, /tf_static, /events ...). Times count from the input's first message.
The rig is always the whole input's, and /tf_static (unless dropped) is written at the window's
start, so a part builds as the whole does. What the selection leaves out is counted as skipped.
"""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

from dflog.app.commands.selection import add_selection_options, selection_from_args
from dflog.world.rig import load_rig

# What --topics and --exclude match, for each format (after each format's options).
SELECTION_HELP = {
    "carmen": "--topics and --exclude match the channels the import makes: /scan (and "
              "/scan/rear), /pose, /tf, /tf_static, /events, the ring's /sonar/s1 ... with "
              "SONAR lines, /pose/truth with TRUEPOS lines.",
    "bag": "--topics and --exclude match the bag's topics (as ros2 bag info or rosbag info "
           "lists them). A transform topic they drop still places the sensors and gives the "
           "/tf chain's /pose: a dropped /tf is not copied (the poses then drive /tf), a "
           "dropped /tf_static leaves the recording without one (its rig keeps the mounts).",
    "table": "--topics and --exclude match the channels the import makes: each sonar's "
             "/sonar/<name>, /pose and /tf when there are poses, /tf_static, /events.",
}
WINDOW_HELP = ("The rig is the whole input's either way, and /tf_static is written at --start "
               "when it cuts into the input, so a part builds as the whole does; what the "
               "selection leaves out is counted as skipped.")
BAG_HELP = ("a ROS 1 .bag or ROS 2 bag (db3 or MCAP): LaserScan, Range, PointCloud, "
            "SonarArray, poses (Odometry, AMCL, PoseStamped, Pose2D), /tf")


def configure(parser: argparse.ArgumentParser) -> None:
    formats = parser.add_subparsers(dest="format", required=True, metavar="FORMAT")
    carmen = formats.add_parser(
        "carmen", help="a CARMEN text log (FLASER, ROBOTLASER1, ODOM, SONAR ... lines)",
        description="Convert a CARMEN log (plain or gzip) into a recording.",
        epilog=_epilog("carmen"),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    carmen.add_argument("log", type=Path, help="the log, .log or .log.gz")
    bags = [formats.add_parser(name, help=BAG_HELP if name == "rosbag" else "= rosbag",
                               description="Convert a ROS 1 or ROS 2 bag into a recording.",
                               epilog=_epilog("bag"),
                               formatter_class=argparse.RawDescriptionHelpFormatter)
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
        description="Convert a text sonar/pose log into a recording, as MAPPING.toml says.",
        epilog=_epilog("table"),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    table.add_argument("mapping", type=Path, help="the mapping, .toml")
    for sub in (carmen, *bags, table):
        sub.add_argument("--out", type=Path, required=True, metavar="REC",
                         help="the recording to write (.mcap)")
        if sub is not table:
            sub.add_argument("--rig", type=Path, help="use this rig (a file, or a built-in rig's "
                                                       "name: dflog rigs) instead of building one")
        sub.add_argument("--force", action="store_true", help="replace REC if it exists")
        # relative times count from the input's first message
        add_selection_options(sub, "bag" if sub in bags else "log" if sub is carmen
                              else "table")


def _epilog(kind: str) -> str:
    """The selection's help for ``kind``, wrapped here: the parser keeps its own line breaks
    (the selection options' group text has some)."""
    return textwrap.fill(f"{SELECTION_HELP[kind]} {WINDOW_HELP}", width=78)


def run(args: argparse.Namespace) -> int:
    topics, window = selection_from_args(args)
    if args.format == "table":
        from recorders.importers.table import import_table

        summary = import_table(args.mapping, args.out, force=args.force, topics=topics,
                               window=window)
    elif args.format == "carmen":
        from recorders.importers.carmen import import_carmen

        rig = load_rig(args.rig) if args.rig else None
        summary = import_carmen(args.log, args.out, rig=rig, force=args.force, topics=topics,
                                window=window)
    else:
        from recorders.importers.rosbag import import_rosbag, parse_mapping

        rig = load_rig(args.rig) if args.rig else None
        summary = import_rosbag(args.bag, args.out, parse_mapping(args.map), rig=rig,
                                base_frame=args.base_frame, force=args.force,
                                pose_from_tf=args.pose_from_tf, topics=topics, window=window)
    print(summary.report())
    print(f"wrote {args.out}")
    return 0
