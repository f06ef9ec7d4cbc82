"""Compare two occupancy maps cell by cell: B is laid onto A's frame and cell size.

A and B are map_server .yaml maps, dflog build folders or grids.mcap files (--grid picks the
grid of a build; default fused). Prints: occupied-set IoU at 0 and 1 cell tolerance (a cell
matched when the other map has an occupied cell centre within 0.5 or 1.5 cells), the free-set
IoU, the share of the cells both cover on which they agree on known/unknown, and of the cells
both know, the share on which they agree free/occupied; with --align or --transform, B's pose
on A and its residual.

--figure out.png draws A, B on A's frame, and their differences: occupied in both black, only
in A red, only in B blue.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from dflog.app.commands.score import add_frame_options
from dflog.errors import DflogError

if TYPE_CHECKING:
    from analysis.outputs import ProbabilityGrid
    from analysis.score import MapInput


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("a", metavar="A", help="the first map (its frame is the comparison's)")
    parser.add_argument("b", metavar="B", help="the second map, laid onto A")
    parser.add_argument("--grid", default="fused", metavar="NAME",
                        help="the grid of a build folder or grids.mcap (default fused)")
    add_frame_options(parser, "A")
    parser.add_argument("--figure", type=Path, metavar="OUT.png",
                        help="draw both maps and their differences")
    parser.add_argument("--force", action="store_true", help="replace --figure if it exists")


def run(args: argparse.Namespace) -> int:
    from analysis.figures import comparison_figure, save_figure
    from analysis.register import Transform
    from analysis.score import compare, read_maps
    from dflog.app.commands.score import describe_alignment
    from dflog.world.output_files import prepare_output_file

    if args.figure is not None:
        if args.figure.suffix.lower() != ".png":
            raise DflogError(f"--figure {args.figure}: expected a .png file")
        prepare_output_file(args.figure, args.force)
    a, b = (_one_grid(read_maps(path), path, args.grid) for path in (args.a, args.b))
    transform = None if args.transform is None else Transform(
        args.transform[0], args.transform[1], math.radians(args.transform[2]))
    try:
        comparison = compare(a, b, transform, args.align)
    except DflogError as error:
        raise DflogError(f"{args.b} onto {args.a}: {error}") from None
    if comparison.alignment is not None:
        print(describe_alignment(f"{args.b} on {args.a}", comparison.alignment),
              file=sys.stderr)
    print(f"| {args.a} vs {args.b} | value |\n|---|---:|")
    for name, value in comparison.values.items():
        print(f"| {name} | {value:.4g} |")
    if args.figure is not None:
        save_figure(comparison_figure(comparison, (args.a, f"{args.b} on A")), args.figure)
        print(f"figure -> {args.figure}", file=sys.stderr)
    return 0


def _one_grid(maps: list[MapInput], path: str, name: str) -> ProbabilityGrid:
    """The grid of ``maps`` to compare: the only one, or the one named ``name``."""
    if len(maps) == 1:
        return maps[0].grid
    for item in maps:
        if item.name == name:
            return item.grid
    raise DflogError(f"{path}: no grid {name!r} (it holds "
                     f"{', '.join(item.name for item in maps)}): expected --grid one of them")
