"""Record a field session from the rig's real sensors: laser, sonar ring, pose, all at once.

Every device runs in its own thread on one host clock; the live status shows each channel's
rate, errors, resyncs, reconnects, the file size and the elapsed time. Ctrl-C or SIGTERM stops
cleanly, as do --duration, the last of --stations and a full disk: the file is always a valid
recording. An unplugged device leaves a gap and an event, not a crash. A rig whose ports are
"emulator:<device>" (recorders/rigs/emulated.toml) is recorded from device emulators that are
started for the session.

examples:
  dflog record --rig my-robot.toml --out lab.mcap
  dflog record --rig my-robot.toml --out lab.mcap --stations recordings/env1/blueprint.toml
  dflog record --rig recorders/rigs/emulated.toml --out emulated.mcap --duration 5
"""

from __future__ import annotations

import argparse
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", required=True, type=Path, metavar="RIG.toml",
                        help="the rig: sensors, mounts and their ports (a file, or a built-in "
                             "rig's name: dflog rigs)")
    parser.add_argument("--out", required=True, type=Path, metavar="REC",
                        help="the recording to write (.mcap)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S seconds (default: until Ctrl-C)")
    parser.add_argument("--stations", type=Path, metavar="FILE",
                        help="stop and go: prompt for each [[station]] of FILE (a blueprint "
                             "will do) and take /pose from the operator")
    parser.add_argument("--force", action="store_true", help="replace REC if it exists")


def run(args: argparse.Namespace) -> int:
    from recorders.session import record

    summary = record(args.rig, args.out, duration=args.duration, stations=args.stations,
                     force=args.force)
    print("\n".join(summary.lines()))
    if summary.signal is not None:  # the file is finished; the exit status still says why
        return 128 + summary.signal
    return 0
