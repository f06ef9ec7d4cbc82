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
the table mapping, docs/rig.md. The formats are registered in recorders/importers/formats.py.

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
from recorders.importers.formats import FORMATS, ImportRequest

WINDOW_HELP = ("The rig is the whole input's either way, and /tf_static is written at --start "
               "when it cuts into the input, so a part builds as the whole does; what the "
               "selection leaves out is counted as skipped.")


def configure(parser: argparse.ArgumentParser) -> None:
    subparsers = parser.add_subparsers(dest="format", required=True, metavar="FORMAT")
    for format_ in FORMATS.values():
        for name in (format_.name, *format_.aliases):
            sub = subparsers.add_parser(
                name, help=format_.help if name == format_.name else f"= {format_.name}",
                description=format_.description,
                epilog=textwrap.fill(f"{format_.selection_help} {WINDOW_HELP}", width=78),
                formatter_class=argparse.RawDescriptionHelpFormatter)
            format_.add_arguments(sub)
            sub.add_argument("--out", type=Path, required=True, metavar="REC",
                             help="the recording to write (.mcap)")
            if format_.takes_rig:
                sub.add_argument("--rig", type=Path,
                                 help="use this rig (a file, or a built-in rig's name: dflog "
                                      "rigs) instead of building one")
            sub.add_argument("--force", action="store_true", help="replace REC if it exists")
            # relative times count from the input's first message
            add_selection_options(sub, "input")
            sub.set_defaults(import_format=format_)


def run(args: argparse.Namespace) -> int:
    topics, window = selection_from_args(args)
    rig_path = getattr(args, "rig", None)
    request = ImportRequest(out=args.out, force=args.force,
                            rig=load_rig(rig_path) if rig_path else None, topics=topics,
                            window=window)
    summary = args.import_format.run(args, request)
    print(summary.report())
    print(f"wrote {args.out}")
    return 0
