"""Rebuild the maps of a recording: the sonar and laser LGMs, the conventional (thresholding)
baseline, the dedicated-filter grids and their fusion.

Writes into DIR, for each grid: <grid>.yaml + <grid>.pgm (ROS map_server), <grid>.prob.npy
(float32 probabilities) and <grid>.known.npy (bool mask); grids.mcap, a derived recording with
one nav_msgs/msg/OccupancyGrid channel per grid (/grid/<grid>) at every snapshot; and
summary.json. The source recording is never modified; the same input gives the same bytes.

Prints each grid's MATCH score against the recording's blueprint, when it has one: the mean over
the blueprint's known cells of 1 + log2 of the probability the map gives to the true state
(1 is perfect, 0 knows nothing, below 0 is worse than knowing nothing).
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING

from dflog.app.commands.options import add_map_options, config_from_args, snapshot_argument

if TYPE_CHECKING:
    from analysis.build.result import BuildResult


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="REC", help="the recording (.mcap)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    add_map_options(parser)
    parser.add_argument("--snapshot", type=snapshot_argument,
                        metavar="station|end|SECONDS|reading",
                        help="when grids.mcap gets a snapshot: at the end of each station "
                             "(default), only at the end, every SECONDS of recording time, or "
                             "after every reading")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TaskID,
        TextColumn,
        TimeRemainingColumn,
    )

    from analysis.build.result import build_maps

    config = config_from_args(args)
    console = Console(stderr=True)
    started = time.perf_counter()
    bar = Progress(TextColumn("building"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("readings"), TimeRemainingColumn(), console=console,
                   transient=True, disable=not console.is_terminal)
    tasks: list[TaskID] = []

    def progress(done: int, total: int) -> None:
        if not tasks:  # the first reading: every check has passed, so a refusal stays one line
            bar.start()
            tasks.append(bar.add_task("build", total=total))
        bar.update(tasks[0], completed=done, total=total)

    try:
        result = build_maps(args.recording, config, args.out, progress)
    finally:
        bar.stop()
    _print_result(result, args.out, time.perf_counter() - started, config.conventional_baseline)
    return 0


def _print_result(result: BuildResult, out: str, elapsed_s: float, baseline: str) -> None:
    from analysis.sync import MAPPED_CODES, REASONS

    # the counts of readings that went into the maps (laser scans count as "mapped")
    mapped_reasons = (*(REASONS[code] for code in MAPPED_CODES), "mapped")
    report = result.report
    frame = report.frame
    print(f"{report.source}: {frame.width} x {frame.height} cells at {frame.resolution:g} m, "
          f"{report.steps} readings mapped, {result.snapshots_written} snapshots, "
          f"{elapsed_s:.1f} s")
    for channel, counts in report.counts.items():
        total = sum(counts.values())
        if total:
            mapped = sum(n for reason, n in counts.items() if reason in mapped_reasons)
            refused = ", ".join(f"{reason} {n}" for reason, n in counts.items()
                                if n and reason not in mapped_reasons)
            print(f"  {channel.replace('_', ' ')}: {mapped} of {total} mapped"
                  + (f" (refused: {refused})" if refused else ""))
    for what, why in report.skipped.items():
        print(f"  not built: {what} ({why})")
    for note in report.notes:
        print(f"  note: {note}")
    width = max(len(name) for name in result.grids)
    header = "MATCH (bits/cell)" if result.match else "MATCH: no blueprint"
    print(f"  {'grid':<{width}}  {'known cells':>11}  {header}")
    for name, grid in result.grids.items():
        score = result.match.get(name)
        shown = "" if score is None else f"{score:.4f}"
        print(f"  {name:<{width}}  {int(grid.known.sum()):>11}  {shown}")
    if result.baseline_match:
        both = ", ".join(f"{name} {score:.4f}" for name, score in result.baseline_match.items())
        print(f"  MATCH of both baselines (conventional is {baseline}): {both}")
    print(f"  written to {out}")
