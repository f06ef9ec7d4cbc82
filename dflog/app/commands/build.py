"""Rebuild the maps of a recording: the sonar and laser LGMs, the conventional (thresholding)
baseline, the dedicated-filter grids and their fusion.

Writes into DIR, for each grid: <grid>.yaml + <grid>.pgm (ROS map_server, trinary: known and
below 0.5 free, above 0.5 occupied, otherwise unknown), <grid>.prob.npy (float32 probabilities),
<grid>.known.npy (bool mask) and <grid>.npz (float64 prob, known and the grid's frame, for
numpy.load); grids.mcap, a derived recording with one nav_msgs/msg/OccupancyGrid channel per
grid (/grid/<grid>) at every snapshot; and summary.json. The source recording is never
modified; the same input gives the same bytes.

Prints each grid's MATCH score against the recording's blueprint, when it has one: the mean over
the blueprint's known cells of 1 + log2 of the probability the map gives to the true state
(1 is perfect, 0 knows nothing, below 0 is worse than knowing nothing).
"""

from __future__ import annotations

import argparse
import math
import time
from typing import TYPE_CHECKING

from analysis.options import REGION_TWO
from analysis.rebuild.config import BuildConfig
from dflog.app.commands.options import add_map_options, config_from_args, snapshot_argument
from dflog.app.progress import progress_bar
from dflog.errors import DflogError

if TYPE_CHECKING:

    from analysis.rebuild.result import BuildResult


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="REC", help="the recording (.mcap)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--force", action="store_true",
                        help="replace an earlier build in DIR (it stays as it was until the new "
                             "one is complete)")
    add_map_options(parser)
    parser.add_argument("--snapshot", type=snapshot_argument,
                        metavar="station|end|SECONDS|reading",
                        help="when grids.mcap gets a snapshot: at the end of each station "
                             "(default), only at the end, every SECONDS of recording time, or "
                             "after every reading")
    real = parser.add_argument_group("real-data options (docs/real-data.md)")
    real.add_argument("--extent", type=extent_argument, metavar="X0,Y0,X1,Y1",
                      help="the grid's extent in metres (default: the blueprint's, else the "
                           "poses and the mapped end points)")
    real.add_argument("--laser-no-return", metavar="ignore|clear:D|clear-if-neighbours:D",
                      help="what a laser beam with no return does: nothing, clear up to D m "
                           "(R: the maximum range), or clear only when both neighbouring beams "
                           f"had no return either (default {BuildConfig.laser_no_return})")
    real.add_argument("--sonar-no-echo", metavar="ignore|clear:D",
                      help="what a sonar reading without echo does (default "
                           f"{BuildConfig.sonar_no_echo}); never occupied evidence")
    real.add_argument("--sonar-region-two", choices=REGION_TWO,
                      help="Region II of the sonar cone: murphy (eq. 4-5 as printed) or floor "
                           f"(never occupied evidence) (default {BuildConfig.sonar_region_two})")
    real.add_argument("--sonar-beam-half-angle", type=float, metavar="DEG",
                      dest="sonar_beam_half_angle_deg",
                      help="the sonar cone's half-angle beta in degrees (default: the rig's)")
    real.add_argument("--readings-per-pose", type=int, metavar="N",
                      help="map at most N readings per sensor while the robot stands at one "
                           "pose (default: all)")


def extent_argument(text: str) -> tuple[float, float, float, float]:
    """argparse type of --extent: four finite numbers x0,y0,x1,y1 with x0 < x1 and y0 < y1."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if not (len(values) == 4 and all(math.isfinite(v) for v in values)
            and values[0] < values[2] and values[1] < values[3]):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected X0,Y0,X1,Y1 in metres with X0 < X1 and Y0 < Y1")
    return values  # type: ignore[return-value]


def run(args: argparse.Namespace) -> int:
    from analysis.rebuild.result import build_maps

    beta_deg = args.sonar_beam_half_angle_deg
    fixed = {} if beta_deg is None else {"sonar_beam_half_angle": math.radians(beta_deg)}
    config = config_from_args(args, **fixed)
    started = time.perf_counter()
    try:
        with progress_bar("building", "readings") as progress:
            result = build_maps(args.recording, config, args.out, progress, force=args.force)
    except OSError as error:  # a full disk, a quota, a folder that refuses the files
        raise DflogError(f"{args.out}: cannot write the build ({error.strerror}); the output "
                         "is as it was") from None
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
