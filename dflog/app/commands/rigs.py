"""List the built-in rigs: the common research robots' sonar rings, ready by name.

  dflog rigs
  dflog import rosbag BAG --out REC.mcap --rig pioneer-3dx

Every command that reads a rig file (--rig of import, simulate and record; emulate's RIG) takes
one of these names as readily; a file of that name in the current folder wins. Each rig's sonar
positions and headings are those of the robot's published parameter file, cited in the rig's
file; the rigs carry no laser (an import takes the laser's mount from the bag's transforms).
See docs/rig.md.
"""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--toml", metavar="NAME",
                        help="print the built-in rig NAME as a rig file, to start one of your own")


def run(args: argparse.Namespace) -> int:
    from dflog.world.rig import load_rig
    from dflog.world.robots import BUILTIN_RIGS, builtin_rig_text

    if args.toml is not None:  # an empty name is refused as any unknown one
        print(builtin_rig_text(args.toml), end="")
        return 0
    rows = [(rig.name, rig.robot, str(len(load_rig(rig.name).sonars)), rig.source)
            for rig in BUILTIN_RIGS]
    table = [("name", "robot", "sonars", "source"), *rows]
    widths = [max(len(row[i]) for row in table) for i in range(3)]
    for name, robot, sonars, source in table:  # the last column unpadded, as long as it is
        print(f"{name:<{widths[0]}}  {robot:<{widths[1]}}  {sonars:<{widths[2]}}  {source}")
    return 0
