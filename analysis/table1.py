"""The paper's Table 1: statistics of named sample blocks, conventional map against DF map.

For each sample block (a rectangle of blueprint reference cells, e.g. P1..P4 in environment #1):
the number of cells, the mean probability sum(x_i)/n and the standard deviation, for the
conventional ("Stepan approach") map and the DF map (the fused map of the filtered LGMs).

Blocks the paper's Table 1 does not have (a blueprint's ``added = true``: env1's P1..P4,
env2's G1, G2, G4 and env3's H1..H3 are the paper's, every other shipped block is dflog's) say
so: ``added`` is true on their rows, and the Markdown table names them "K1 (added)".

The paper prints the standard deviation as sqrt(sum (x - mean)^2) / (n - 1) (section 6), which is
not a standard deviation; the default here is the sample standard deviation
sqrt(sum (x - mean)^2 / (n - 1)). The printed form is kept as the named option "paper-misprint".
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from analysis.align import Frame, Placed, map_block
from analysis.options import STD_FORMULAS
from dflog.errors import ConfigError
from dflog.world.blueprint import SampleBlock, read_sample_block
from dflog.world.files import read_text
from dflog.world.toml_checker import TomlChecker, parse_toml

if TYPE_CHECKING:
    import polars as pl


# The two maps Table 1 compares, by their names in build_maps' result.grids.
CONVENTIONAL_GRID = "conventional"
DF_GRID = "fused"

COLUMNS = ("recording", "environment", "sample", "added", "total_cells",
           "conventional_mean", "conventional_std", "df_mean", "df_std")

ADDED_MARK = " (added)"  # after the name of a block that is not the paper's, in Markdown
_ADDED_NOTE = "(added): a sample block of dflog's, not one of the paper's Table 1."

_HEADER = ("Environment", "Sample (position)", "Total cells",
           "Stepan approach: mean probability", "Stepan approach: standard deviation",
           "Proposed approach using DF: mean probability",
           "Proposed approach using DF: standard deviation")


def check_std_formula(formula: str) -> None:
    """Refuse a standard-deviation formula that is not one of STD_FORMULAS."""
    if formula not in STD_FORMULAS:
        raise ConfigError(f"standard deviation formula {formula!r}: expected one of "
                          f"{', '.join(STD_FORMULAS)}")


def standard_deviation(values: np.ndarray, formula: str = "sample") -> float:
    """Spread of ``values``: "sample" sqrt(sum (x-mean)^2/(n-1)), or the paper's printed formula.

    "paper-misprint" is sqrt(sum (x-mean)^2)/(n-1), as section 6 prints it. NaN for n < 2.
    """
    check_std_formula(formula)
    n = values.size
    if n < 2:
        return float("nan")
    squares = float(np.sum((values - values.mean()) ** 2))
    if formula == "sample":
        return math.sqrt(squares / (n - 1))
    return math.sqrt(squares) / (n - 1)


def block_statistics(prob: np.ndarray, row: int, col: int, rows: int, cols: int,
                     formula: str = "sample") -> tuple[int, float, float]:
    """(total cells, mean probability, standard deviation) of a block of ``prob``."""
    values = prob[row:row + rows, col:col + cols].astype(np.float64).ravel()
    return values.size, float(values.mean()), standard_deviation(values, formula)


def table1_rows(recording: str, environment: str, conventional: np.ndarray, fused: np.ndarray,
                grid_frame: Frame, blocks: Iterable[SampleBlock], block_frame: Placed,
                formula: str = "sample") -> list[dict[str, object]]:
    """One Table 1 row per sample block; blocks are in ``block_frame`` cells (the blueprint's).

    Raises DflogError naming the block when it does not lie inside the grid.
    """
    rows: list[dict[str, object]] = []
    for block in blocks:
        placed = map_block(block.name, block.row, block.col, block.rows, block.cols,
                           block_frame, grid_frame)
        total, conv_mean, conv_std = block_statistics(conventional, *placed, formula=formula)
        _, df_mean, df_std = block_statistics(fused, *placed, formula=formula)
        rows.append({"recording": recording, "environment": environment, "sample": block.name,
                     "added": block.added, "total_cells": total, "conventional_mean": conv_mean,
                     "conventional_std": conv_std, "df_mean": df_mean, "df_std": df_std})
    return rows


def table1_frame(rows: Sequence[dict[str, object]]) -> pl.DataFrame:
    """Table 1 rows as a DataFrame with COLUMNS, in the given order; a row without ``added``
    is one of the paper's blocks."""
    import polars as pl  # loads when a table is made, not when the command line parses

    schema = {"recording": pl.String, "environment": pl.String, "sample": pl.String,
              "added": pl.Boolean, "total_cells": pl.Int64, "conventional_mean": pl.Float64,
              "conventional_std": pl.Float64, "df_mean": pl.Float64, "df_std": pl.Float64}
    return pl.DataFrame([{"added": False, **row} for row in rows], schema=schema, orient="row")


def _fmt(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.3f}"


def _environment_labels(table: pl.DataFrame) -> list[str]:
    """Environment names, qualified by the recording where one environment has several."""
    import polars as pl

    per_env = table.group_by("environment").agg(pl.col("recording").n_unique())
    several = set(per_env.filter(pl.col("recording") > 1)["environment"].to_list())
    return [f"{env} ({rec})" if env in several else env
            for env, rec in zip(table["environment"], table["recording"], strict=True)]


def to_markdown(table: pl.DataFrame) -> str:
    """The paper's layout: the environment on the first row of its group, then one row a sample.

    A block that is not the paper's is named with ADDED_MARK, and a note under the table says
    what the mark means."""
    lines = ["| " + " | ".join(_HEADER) + " |", "|" + "---|" * 2 + "---:|" * 5]
    previous = None
    for label, row in zip(_environment_labels(table), table.iter_rows(named=True), strict=True):
        shown = label if label != previous else ""
        previous = label
        sample = row["sample"] + (ADDED_MARK if row["added"] else "")
        cells = [shown, sample, str(row["total_cells"]),
                 _fmt(row["conventional_mean"]), _fmt(row["conventional_std"]),
                 _fmt(row["df_mean"]), _fmt(row["df_std"])]
        lines.append("| " + " | ".join(cells) + " |")
    if table["added"].any():
        lines += ["", _ADDED_NOTE]
    return "\n".join(lines) + "\n"


def to_csv(table: pl.DataFrame) -> str:
    """Every column on every row (tidy), full precision."""
    return table.write_csv()


def load_sample_blocks(path: str | os.PathLike[str]) -> list[SampleBlock]:
    """Sample blocks from a TOML file of ``[[sample]]`` tables, laid out as in a blueprint file.

    Each table: ``name``, ``row``, ``col``, ``rows``, ``cols`` (blueprint reference cells, row 0
    at the blueprint origin), ``truth`` ("occupied" or "free") and optionally ``added`` (true
    for a block that is not one of the paper's).
    """
    text = read_text(Path(path), "sample blocks file")
    checker = TomlChecker(str(path))
    tables = checker.tables(parse_toml(text, str(path)), "sample")
    if not tables:
        raise checker.fail("sample", "expected one or more [[sample]] tables")
    blocks = [read_sample_block(checker, table, f"sample[{index}]")
              for index, table in enumerate(tables)]
    names = [block.name for block in blocks]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise checker.fail("sample", f"names must be unique, repeated: {', '.join(repeated)}")
    return blocks
