"""Measure rebuilt maps against their blueprints over many recordings, and the paper's Table 1.

Every recording is rebuilt (the same as `dflog build`), each requested grid is scored against the
blueprint attached to the recording (docs/metrics.md defines every metric), and the sample
blocks (the blueprint's, or --samples FILE.toml) give Table 1: conventional map against DF map.

Output: --out FILE.parquet or FILE.csv holds one row per (recording, grid, metric[, step]); the
Table 1 view is printed and written beside it as FILE.table1.md and FILE.table1.csv. --out
FILE.md holds both tables. A recording that fails is reported and the others go on; the exit
status is then 1, and when no recording succeeds nothing is written. Existing outputs are
replaced only with --force; each appears only when it is complete.
"""

from __future__ import annotations

import argparse
import os
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

from analysis.options import STD_FORMULAS
from analysis.rebuild.config import REPORT_GRIDS
from dflog.app import interrupts
from dflog.app.commands.options import add_map_options, build_options, check_recording_inputs
from dflog.errors import DflogError

if TYPE_CHECKING:
    import polars as pl

    from analysis.batch import BatchResult
    from dflog.world.blueprint import SampleBlock

OUTPUT_SUFFIXES = (".parquet", ".csv", ".md")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recordings", nargs="+", metavar="REC|DIR|GLOB",
                        help="recordings: .mcap files, directories (searched below) or globs")
    parser.add_argument("--out", required=True, type=Path, metavar="FILE",
                        help="FILE.parquet, FILE.csv (tidy metrics) or FILE.md (both tables)")
    parser.add_argument("--grids", nargs="+", choices=REPORT_GRIDS, default=list(REPORT_GRIDS),
                        metavar="GRID",
                        help=f"grids to score (default all: {' '.join(REPORT_GRIDS)}; "
                             "conventional is the --conventional-baseline one, the last two "
                             "are both baselines)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                        help="local worker processes (default: one per core)")
    parser.add_argument("--cluster", metavar="tcp://HOST:PORT",
                        help="run on this Dask scheduler instead (needs dflog[cluster])")
    parser.add_argument("--per-step", action="store_true",
                        help="score every build snapshot, adding a 'step' column")
    parser.add_argument("--samples", type=Path, metavar="FILE.toml",
                        help="sample blocks ([[sample]] tables, blueprint cells) for Table 1 "
                             "instead of the blueprint's own")
    parser.add_argument("--std-formula", choices=STD_FORMULAS, default="sample",
                        help="Table 1 standard deviation: the sample standard deviation "
                             "(default) or the paper's printed sqrt(sum (x-mean)^2)/(n-1)")
    add_map_options(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--force", action="store_true", help="replace the outputs if they exist")


def run(args: argparse.Namespace) -> int:
    from analysis.batch import collect_recordings, run_batch
    from analysis.cluster import check_address
    from analysis.jobs import MetricsJob
    from analysis.rebuild.config import BuildConfig, check_config
    from analysis.table1 import load_sample_blocks, to_markdown
    from dflog.world.output_files import prepare_output_file

    if args.out.suffix not in OUTPUT_SUFFIXES:
        raise DflogError(f"--out {args.out}: expected a file ending in "
                         f"{', '.join(OUTPUT_SUFFIXES)}")
    if args.cluster is not None:
        check_address(args.cluster)
    check_recording_inputs(args.recordings)
    for path in output_paths(args.out):
        prepare_output_file(path, args.force)
    paths, problems = collect_recordings(args.recordings)
    options = tuple(sorted(build_options(args).items()))
    check_config(BuildConfig(**dict(options)))  # the same for every recording: refused first
    paths = readable(paths, problems)
    for _, message in problems:
        print(f"dflog metrics: {message}", file=sys.stderr)
    blocks = None if args.samples is None else tuple(load_sample_blocks(args.samples))
    if blocks is not None:
        check_blocks(blocks, paths, args.samples)
    jobs = [MetricsJob(path, grids=tuple(args.grids), per_step=args.per_step,
                       std_formula=args.std_formula, sample_blocks=blocks,
                       build_options=options) for path in paths]
    # a Ctrl-C dropped on the way stops the batch at its next recording
    result = run_batch(jobs, workers=args.workers, cluster=args.cluster,
                       progress=not args.no_progress, step=interrupts.raise_noted)
    for recording, message in result.problems:
        # most messages name their recording already (a RecordingError's do)
        shown = message if message.startswith(f"{recording}: ") else f"{recording}: {message}"
        print(f"dflog metrics: {shown}", file=sys.stderr)
    failed = len(problems) + len(result.problems)
    if not result.succeeded:
        print(f"dflog metrics: no recording succeeded ({failed} problem(s)): nothing written to "
              f"{args.out}", file=sys.stderr)
        return 1
    print(to_markdown(result.table1), end="")
    write_outputs(result, args.out, args.force)
    print(f"{len(paths)} recording(s), {result.metrics.height} metric rows, "
          f"{result.table1.height} Table 1 rows -> {args.out}"
          + (f"; {failed} problem(s)" if failed else ""), file=sys.stderr)
    return 1 if failed else 0


def readable(paths: list[str], problems: list[tuple[str, str]]) -> list[str]:
    """The recordings that open; each one that does not is a problem (its one line), and when
    none opens, the refusal is the error itself: a bad recording alone is one line and its own
    exit status, before any worker starts."""
    from dflog.recording.reader import open_recording

    kept: list[str] = []
    refusals: list[DflogError] = []
    for path in paths:
        try:
            open_recording(path)
        except DflogError as error:
            refusals.append(error)
            problems.append((path, str(error)))
        else:
            kept.append(path)
    if not kept and len(refusals) == 1 and len(problems) == 1:
        raise refusals[0]
    return kept


def check_blocks(blocks: tuple[SampleBlock, ...], paths: list[str], source: Path) -> None:
    """Refuse a --samples block that does not lie wholly inside the blueprint grid of every
    recording, before any recording is built: it would only give a partial Table 1. A recording
    that cannot be opened or has no blueprint is left to its job, which reports it."""
    from dflog.recording.reader import open_recording

    for path in paths:
        try:
            blueprint = open_recording(path).blueprint
        except DflogError:
            continue
        if blueprint is None:
            continue
        frame = blueprint.frame
        for block in blocks:
            if (block.row >= 0 and block.col >= 0 and block.row + block.rows <= frame.height
                    and block.col + block.cols <= frame.width):
                continue
            left, right, bottom, top = frame.extent
            raise DflogError(
                f"{source}: sample {block.name} (row {block.row}, col {block.col}, {block.rows} x "
                f"{block.cols} cells) lies outside the blueprint grid of {path}: expected rows "
                f"0..{frame.height - 1} and cols 0..{frame.width - 1} (x {left:g}..{right:g} m, "
                f"y {bottom:g}..{top:g} m)")


def output_paths(out: Path) -> list[Path]:
    """The files written for ``--out``: ``out``, and Table 1 beside it unless it is .md."""
    if out.suffix == ".md":
        return [out]
    stem = out.with_suffix("")
    return [out, Path(f"{stem}.table1.md"), Path(f"{stem}.table1.csv")]


def write_outputs(result: BatchResult, out: Path, force: bool) -> None:
    """The tidy metrics in ``out``'s format; Table 1 inside (.md) or beside it. Every file is
    written under a temporary name and all are renamed into place once all are complete."""
    from analysis.table1 import to_csv, to_markdown
    from dflog.world.output_files import output_file

    try:
        with ExitStack() as stack:
            partials = [stack.enter_context(output_file(path, force))
                        for path in output_paths(out)]
            if out.suffix == ".md":
                partials[0].write_text("# Table 1\n\n" + to_markdown(result.table1)
                                       + "\n# Blueprint metrics\n\n"
                                       + metrics_markdown(result.metrics), encoding="utf-8")
            else:
                if out.suffix == ".parquet":
                    result.metrics.write_parquet(partials[0])
                else:
                    result.metrics.write_csv(partials[0])
                partials[1].write_text(to_markdown(result.table1), encoding="utf-8")
                partials[2].write_text(to_csv(result.table1), encoding="utf-8")
    except OSError as error:
        raise DflogError(f"{error.filename or out}: cannot write the results "
                         f"({error.strerror})") from None


def metrics_markdown(metrics: pl.DataFrame) -> str:
    """One table per recording: a row per metric, a column per grid (the last step if per-step)."""
    import polars as pl

    if "step" in metrics.columns:
        last = metrics.group_by("recording").agg(pl.col("step").max().alias("last"))
        metrics = metrics.join(last, on="recording").filter(pl.col("step") == pl.col("last"))
    sections = []
    for (recording,), rows in metrics.group_by("recording", maintain_order=True):
        grids = rows["grid"].unique(maintain_order=True).to_list()
        values = {(row["metric"], row["grid"]): row["value"] for row in rows.iter_rows(named=True)}
        environment = rows["environment"][0]
        at_step = f", step {rows['step'][0]}" if "step" in rows.columns else ""
        lines = [f"## {recording} ({environment}{at_step})", "",
                 "| metric | " + " | ".join(grids) + " |", "|---|" + "---:|" * len(grids)]
        for metric in rows["metric"].unique(maintain_order=True):
            cells = [_fmt(values.get((metric, grid))) for grid in grids]
            lines.append(f"| {metric} | " + " | ".join(cells) + " |")
        sections.append("\n".join(lines) + "\n")
    return "\n".join(sections)


def _fmt(value: float | None) -> str:
    if value is None or value != value:
        return "n/a"
    return f"{value:.4g}"
