"""Simulate the rig in an environment and write a recording.

Stop-and-go (--stations): the robot drives to each planned station of the blueprint, stops, and
the sensors read only while it stands still; /pose is the station the operator enters. Otherwise
it drives the blueprint's path at 0.3 m/s (once, or back and forth for --duration seconds) with
/pose from drifting odometry. /pose/truth always holds the true pose. The same seed gives the
same bytes.

ENV random:SEED is a generated room (dflog.world.generated): 4-10 m a side, a rectangle or an
L, with glass windows, a mirror, absorbent panels and obstacles drawn from SEED, 6-12 stations
and a tour. The room comes from SEED and the noise from --seed, independently. The recording
carries the room's blueprint, so build and metrics score it without a file.

examples:
  dflog simulate env1 --out env1.mcap --stations
  dflog simulate random:7 --out room7.mcap --stations --seed 1
  dflog simulate env1 --out tour.mcap --duration 600 --seed 7
  dflog simulate my-room.toml --out room.mcap --rig my-robot.toml
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from recorders.rigs import PAPER_ROBOT


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("environment", metavar="ENV",
                        help="a shipped environment (env1..env6), random:SEED (a generated "
                             "room) or a blueprint .toml/.yaml")
    parser.add_argument("--out", required=True, type=Path, metavar="REC",
                        help="the recording to write (.mcap)")
    parser.add_argument("--seed", type=int, default=1,
                        help="random seed of the sensor noise and placement (default: 1)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--duration", type=float, metavar="S",
                      help="drive the path back and forth for S seconds")
    mode.add_argument("--stations", action="store_true",
                      help="stop and go through the blueprint's stations")
    parser.add_argument("--rig", type=Path, metavar="RIG.toml",
                        help=f"rig description, or a built-in rig's name (dflog rigs) "
                             f"(default: {PAPER_ROBOT.parent.name}/{PAPER_ROBOT.name})")
    parser.add_argument("--sonar-multipath", action="store_true",
                        help="the sonars also hear multipath echoes: a ray glancing off a "
                             "smooth surface reads its whole path to the next surface that "
                             "echoes it back (one bounce; off by default, as in the shipped "
                             "recordings; the session metadata says when it was on)")
    parser.add_argument("--force", action="store_true", help="replace REC if it exists")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from recorders.sim.session import simulate

    console = Console(stderr=True)
    started = time.perf_counter()
    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeRemainingColumn(), console=console, transient=True,
                  disable=not console.is_terminal) as bar:
        task = bar.add_task("simulating", total=None)
        summary = simulate(args.environment, args.out, seed=args.seed, duration=args.duration,
                           stations=args.stations, rig=args.rig, force=args.force,
                           sonar_multipath=args.sonar_multipath,
                           progress=lambda done, total: bar.update(task, completed=done,
                                                                   total=total))
    elapsed = time.perf_counter() - started
    print(f"{summary.path}: {summary.environment}, {summary.mode}, seed {summary.seed}, "
          f"{summary.duration_s:.1f} s simulated in {elapsed:.1f} s, "
          f"{summary.size_bytes / 1e6:.2f} MB")
    if summary.stations:
        print(f"  stations: {summary.stations}")
    if args.sonar_multipath:
        print("  sonar multipath: on")
    print("  messages per topic:")
    width = max(len(topic) for topic in summary.messages)
    for topic, count in sorted(summary.messages.items()):
        print(f"    {topic:<{width}}  {count:>7,}")
    return 0
