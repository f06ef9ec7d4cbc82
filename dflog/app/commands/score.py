"""Score any occupancy map against a blueprint: every blueprint metric of docs/metrics.md.

MAP is a ROS map_server map (.yaml beside its PGM or PNG: mode trinary/scale/raw, negate and
the thresholds read as map_server reads them), a dflog build folder (every grid, from its
<grid>.npz; an older build's .prob.npy) or a build's grids.mcap (every grid's last snapshot).
One row per map x grid x metric in --out (FILE.md, FILE.csv or FILE.parquet, the tidy layout
of dflog metrics).

A map in another frame than the blueprint: --transform X,Y,YAW_DEG gives its pose on the
blueprint (a map point p lies at R(yaw) p + (x, y)); --align finds it (a coarse correlative
search, then the chamfer distance refined) and reports it with its residual. The map keeps its
cell size; the blueprint is drawn at it.

The boundary scores need the faces the sensors could see: from --recording REC's views (the
recording a build was made from), else from the blueprint's stations (360-degree views of
5.6 m), else they are NaN with a note. docs/metrics.md, "Scoring any map", has every rule.

A bad map, an alignment that finds no overlap, or a map that shares no cell with the blueprint
is one error line each and exit status 2; nothing is written.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from dflog.errors import DflogError

if TYPE_CHECKING:
    from analysis.score import Alignment
    from dflog.world.blueprint import Blueprint

OUTPUT_SUFFIXES = (".md", ".csv", ".parquet")


def transform_argument(text: str) -> tuple[float, float, float]:
    """argparse type of --transform: X,Y,YAW_DEG, three finite numbers (m, m, degrees)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected X,Y,YAW_DEG (metres, metres, degrees), e.g. 0.5,-1.2,90")
    return values  # type: ignore[return-value]


def add_frame_options(parser: argparse.ArgumentParser, onto: str) -> None:
    """--transform and --align (exclusive), shared with dflog compare."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--transform", type=transform_argument, metavar="X,Y,YAW_DEG",
                       help=f"the map's pose on {onto}: a map point p lies at R(yaw) p + (x, y) "
                            "(metres, degrees)")
    group.add_argument("--align", action="store_true",
                       help=f"find that pose: rotations searched by FFT correlation, then the "
                            f"chamfer distance to {onto}'s walls refined; reported with its "
                            "residual (stderr and the output)")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("maps", nargs="+", metavar="MAP",
                        help="map_server .yaml files, dflog build folders or grids.mcap files")
    parser.add_argument("--blueprint", required=True, type=Path, metavar="BP",
                        help="the reference: a blueprint .toml, a map_server .yaml, or a "
                             "recording .mcap carrying one")
    parser.add_argument("--out", required=True, type=Path, metavar="FILE",
                        help="FILE.md (a table per map), FILE.csv or FILE.parquet (tidy rows: "
                             "map, blueprint, grid, metric, value)")
    add_frame_options(parser, "the blueprint")
    parser.add_argument("--recording", metavar="REC",
                        help="the recording the maps were made from: its sensors' views give "
                             "the observable faces of the boundary scores (default: the "
                             "blueprint's stations)")
    parser.add_argument("--force", action="store_true", help="replace --out if it exists")


def run(args: argparse.Namespace) -> int:
    from analysis.register import Transform
    from analysis.score import read_maps, recording_views, score_map, score_rows
    from dflog.world.output_files import prepare_output_file

    if args.out.suffix not in OUTPUT_SUFFIXES:
        raise DflogError(f"--out {args.out}: expected a file ending in "
                         f"{', '.join(OUTPUT_SUFFIXES)}")
    prepare_output_file(args.out, args.force)
    blueprint = load_reference(args.blueprint)
    transform = None if args.transform is None else Transform(
        args.transform[0], args.transform[1], math.radians(args.transform[2]))
    items, problems = [], []
    for path in args.maps:
        try:
            items += read_maps(path)
        except DflogError as error:
            problems.append(str(error))
    if problems:
        return _refuse(problems)
    views_by_config: dict[str, list] = {}
    rows, notes = [], []
    for item in items:
        views, views_from = None, ""
        if args.recording is not None:
            if item.recording is not None and item.recording != Path(args.recording).name:
                notes.append(f"{item.source}: built from {item.recording}, scored with the "
                             f"views of {args.recording}")
            key = repr(sorted((item.config or {}).items()))
            if key not in views_by_config:
                views_by_config[key] = recording_views(args.recording, item.config)
            views, views_from = views_by_config[key], f"the views of {args.recording}"
        elif item.recording is not None:
            notes.append(f"{item.source} ({item.name}): built from {item.recording}; pass "
                         "--recording to take the faces from its views")
        try:
            score = score_map(item, blueprint, transform, args.align, views, views_from)
        except DflogError as error:
            problems.append(str(error))
            continue
        notes += score.notes
        notes.append(f"{item.source} ({item.name}): faces from {score.faces}")
        if score.alignment is not None:
            print(describe_alignment(f"{item.source} ({item.name})", score.alignment),
                  file=sys.stderr)
        rows += score_rows(item, blueprint, score)
    if problems:
        return _refuse(problems)
    write_scores(rows, notes, args.out, args.force)
    print(f"{len(items)} grid(s) of {len(args.maps)} map(s) scored against {blueprint.name} -> "
          f"{args.out}", file=sys.stderr)
    return 0


def _refuse(problems: list[str]) -> int:
    for message in problems:
        print(f"dflog score: error: {message}", file=sys.stderr)
    return DflogError.exit_code


def describe_alignment(what: str, alignment: Alignment) -> str:
    """One line: the transform, how it was had, and its residual."""
    t = alignment.transform
    return (f"{what}: transform {alignment.how} x {t.x:+.3f} m, y {t.y:+.3f} m, yaw "
            f"{math.degrees(t.yaw):+.2f} deg; residual {alignment.chamfer_mean_m:.3f} m mean "
            f"chamfer, {alignment.within_one_cell:.1%} of occupied cells within one cell")


def load_reference(path: Path) -> Blueprint:
    """The blueprint of --blueprint: a .toml or map_server .yaml, or a recording's."""
    from dflog.world.blueprint import load_blueprint

    if path.suffix != ".mcap":
        return load_blueprint(path)
    from dflog.recording.reader import open_recording

    blueprint = open_recording(path).blueprint
    if blueprint is None:
        raise DflogError(f"--blueprint {path}: the recording carries no blueprint")
    return blueprint


def write_scores(rows: list[dict[str, object]], notes: list[str], out: Path,
                 force: bool) -> None:
    """The tidy rows in ``out``'s format (Markdown: a table per map as dflog metrics writes
    them, then the notes); the file appears only when complete."""
    import polars as pl

    from dflog.app.commands.metrics import metrics_markdown
    from dflog.world.output_files import output_file

    frame = pl.DataFrame(rows, schema={"map": pl.String, "blueprint": pl.String,
                                       "grid": pl.String, "metric": pl.String,
                                       "value": pl.Float64}, orient="row")
    try:
        with output_file(out, force) as partial:
            if out.suffix == ".md":
                tables = metrics_markdown(frame.rename({"map": "recording",
                                                        "blueprint": "environment"}))
                text = "# Scores\n\n" + tables + "\n# Notes\n\n" + "".join(
                    f"- {note}\n" for note in notes)
                partial.write_text(text, encoding="utf-8")
            elif out.suffix == ".csv":
                frame.write_csv(partial)
            else:
                frame.write_parquet(partial)
    except OSError as error:
        raise DflogError(f"{error.filename or out}: cannot write the scores "
                         f"({error.strerror})") from None
