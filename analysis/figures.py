"""Figures a paper would print, as PNG (matplotlib, Agg backend, imported when a figure is drawn):

- ``map_panel``: the grids of one recording side by side, each with the blueprint's occupied
  cells outlined over it (the paper's Figures 4 and 5);
- ``paired_plot``: per pair and metric, the mean paired difference with its 95% bootstrap
  interval, signed so that right of zero means a is better;
- ``block_means``: Table 1's sample blocks, the mean probability of each configuration's map.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from analysis.metrics import METRIC_SENSE
from dflog.errors import DflogError
from dflog.recording.writer import output_file
from dflog.world.blueprint import OCCUPIED

if TYPE_CHECKING:
    import polars as pl

    from analysis.outputs import ProbabilityGrid

DPI = 110


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")  # files only: never a window, works without a display
    import matplotlib.pyplot as plt

    return plt


def _save(figure: Any, out: Path) -> Path:
    """Write ``figure`` to ``out`` (it appears only when complete; the caller has checked that
    ``out`` may be replaced)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with output_file(out, force=True) as partial:
            figure.savefig(partial, format=out.suffix.lstrip(".").lower() or "png", dpi=DPI,
                           bbox_inches="tight", metadata={"Software": None})
    except OSError as error:
        raise DflogError(f"{out}: cannot write the figure ({error.strerror})") from None
    finally:
        _pyplot().close(figure)
    return out


def map_panel(grids: Mapping[str, ProbabilityGrid], truth: np.ndarray, out: Path,
              title: str = "") -> Path:
    """The grids side by side (P(occupied), white free, black occupied, grey unknown), the
    blueprint's walls outlined in red over each."""
    plt = _pyplot()
    names = list(grids)
    if not names:
        raise DflogError(f"{out}: no grid to draw")
    columns = min(4, len(names))
    rows = -(-len(names) // columns)
    figure, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 3.0 * rows + 0.4),
                                squeeze=False)
    walls = (truth == OCCUPIED).astype(float)
    for ax, name in zip(axes.flat, names, strict=False):
        grid = grids[name]
        shown = np.where(grid.known, grid.prob, np.nan)
        f = grid.frame
        extent = (f.origin_x, f.origin_x + f.width * f.resolution, f.origin_y,
                  f.origin_y + f.height * f.resolution)
        cmap = plt.get_cmap("gray_r").with_extremes(bad="#c8d0dc")  # unknown cells
        ax.imshow(shown, origin="lower", cmap=cmap, vmin=0.0, vmax=1.0, extent=extent,
                  interpolation="nearest")
        if walls.shape == shown.shape and walls.any():
            ax.contour(walls, levels=[0.5], colors="#d62728", linewidths=0.6, origin="lower",
                       extent=extent)
        ax.set_title(name, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    if title:
        figure.suptitle(title, fontsize=10)
    return _save(figure, out)


# The colour of each verdict of analysis.stats: green a better, red b better, blue a tie
# shown within the margin, grey nothing shown.
VERDICT_COLOURS = {"a better": "#2ca02c", "b better": "#d62728", "equivalent": "#1f77b4",
                   "inconclusive": "#7f7f7f"}


def paired_plot(pairs: pl.DataFrame, out: Path) -> Path:
    """One row per (pair, metric): the mean a - b of the room means and its room-clustered
    interval, signed by the metric's sense so that right of zero always means a is better, and
    coloured by the pair's verdict (``VERDICT_COLOURS``); exploratory pairs marked "(expl.)"."""
    plt = _pyplot()
    rows = list(pairs.iter_rows(named=True))
    if not rows:
        raise DflogError(f"{out}: the study names no pair to plot")
    metrics = list(dict.fromkeys(r["metric"] for r in rows))
    figure, axes = plt.subplots(1, len(metrics), figsize=(2.6 * len(metrics) + 2.2,
                                                          0.42 * len(rows) / len(metrics) + 1.2),
                                squeeze=False, sharey=True)
    for ax, metric in zip(axes.flat, metrics, strict=True):
        mine = [r for r in rows if r["metric"] == metric]
        sense = METRIC_SENSE.get(metric, 1) or 1
        y = np.arange(len(mine))[::-1]
        mean = np.array([r["mean"] for r in mine]) * sense
        bounds = np.array([[r["low"], r["high"]] for r in mine]) * sense
        low, high = bounds.min(axis=1), bounds.max(axis=1)
        colours = [VERDICT_COLOURS[r["verdict"]] for r in mine]
        for yi, m, lo, hi, colour in zip(y, mean, low, high, colours, strict=True):
            ax.errorbar([m], [yi], xerr=[[m - lo], [hi - m]], fmt="o", color=colour,
                        capsize=3, markersize=4)
        ax.axvline(0.0, color="black", linewidth=0.6)
        ax.set_title(metric + ("" if sense > 0 else " (sign flipped)"), fontsize=9)
        ax.set_yticks(y, [f"{r['a']} - {r['b']}" + ("" if r["primary"] else " (expl.)")
                          for r in mine], fontsize=8)
        ax.tick_params(axis="x", labelsize=8)
    handles = [plt.Line2D([], [], marker="o", linestyle="", color=colour, label=name)
               for name, colour in VERDICT_COLOURS.items()]
    figure.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8,
                  frameon=False)
    figure.suptitle("paired difference of room means, 95% room-clustered interval (right of 0: "
                    "a better)",
                    fontsize=10, y=1.0 + 0.5 / figure.get_figheight())
    return _save(figure, out)


def block_means(blocks: pl.DataFrame, configurations: list[str], out: Path) -> Path:
    """Table 1's blocks: per block, the mean probability of each configuration's map averaged
    over the recordings (bars) with the truth marked (occupied 1, free 0)."""
    plt = _pyplot()
    if blocks.height == 0:
        raise DflogError(f"{out}: no sample block to plot")
    keys = list(dict.fromkeys(zip(blocks["environment"], blocks["sample"], strict=True)))
    width = 0.8 / max(1, len(configurations))
    figure, ax = plt.subplots(figsize=(max(6.0, 0.55 * len(keys) * len(configurations) / 2),
                                       3.4))
    x = np.arange(len(keys))
    for index, name in enumerate(configurations):
        part = blocks.filter(blocks["configuration"] == name)
        means = []
        for environment, sample in keys:
            values = part.filter((part["environment"] == environment)
                                 & (part["sample"] == sample))["mean"]
            means.append(float(values.mean()) if values.len() else np.nan)
        ax.bar(x + (index - (len(configurations) - 1) / 2) * width, means, width, label=name)
    truths = dict(zip(zip(blocks["environment"], blocks["sample"], strict=True), blocks["truth"],
                      strict=True))
    ax.scatter(x, [1.0 if truths[k] == "occupied" else 0.0 for k in keys], marker="_", s=300,
               color="black", label="truth", zorder=3)
    ax.set_xticks(x, [f"{e}\n{s}" for e, s in keys], fontsize=7)
    ax.set_ylabel("mean P(occupied)")
    ax.set_ylim(0.0, 1.05)
    ax.legend(fontsize=7, ncol=min(4, len(configurations) + 1), loc="upper center",
              bbox_to_anchor=(0.5, -0.18))
    ax.set_title("Table 1 sample blocks: mean probability per map", fontsize=10)
    return _save(figure, out)
