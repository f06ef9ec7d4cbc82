"""Figures a paper would print, as matplotlib ``Figure`` objects (matplotlib imported when a
figure is drawn); ``save_figure`` writes one, as the ``dflog study`` and ``dflog figure``
commands do:

- ``grid_figure``: one grid on metric axes (x and y in metres), for a notebook;
- ``map_panel``: the grids of one recording side by side, each with the blueprint's occupied
  cells outlined over it (the paper's Figures 4 and 5);
- ``paired_plot``: per pair and metric, the mean of the room means of the paired difference
  with its 95% room-clustered interval, coloured by the verdict, signed so that right of zero
  means a is better;
- ``block_means``: Table 1's sample blocks, the mean probability of each configuration's map;
- ``comparison_figure``: two maps on one frame and their differences (``dflog compare``).

The figures are made without pyplot: they belong to no window and no global figure list, so
drawing one never opens a window, never changes a notebook's backend and needs no closing.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from analysis.metrics import metric_sense
from dflog.errors import DflogError
from dflog.world.blueprint import OCCUPIED
from dflog.world.output_files import output_file

if TYPE_CHECKING:
    import polars as pl
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from analysis.outputs import ProbabilityGrid
    from analysis.score import Comparison
    from dflog.world.blueprint import Blueprint

DPI = 110
UNKNOWN_COLOUR = "#c8d0dc"
WALL_COLOUR = "#d62728"


def _new_figure(width: float, height: float) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height))


def save_figure(figure: Figure, out: Path) -> Path:
    """Write ``figure`` to ``out`` in the format its suffix names (PNG without one); the file
    appears only when complete, and replaces an earlier one (the caller has checked that it
    may)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with output_file(out, force=True) as partial:
            figure.savefig(partial, format=out.suffix.lstrip(".").lower() or "png", dpi=DPI,
                           bbox_inches="tight", metadata={"Software": None})
    except OSError as error:
        raise DflogError(f"{out}: cannot write the figure ({error.strerror})") from None
    return out


def _draw_grid(ax: Axes, grid: ProbabilityGrid, truth: np.ndarray | None) -> Any:
    """``grid`` on ``ax`` in metres (P(occupied): white free, black occupied, grey unknown),
    the walls of ``truth`` (a blueprint raster on the grid's frame) outlined in red; returns
    the image."""
    from matplotlib import colormaps

    shown = np.where(grid.known, grid.prob, np.nan)
    cmap = colormaps["gray_r"].with_extremes(bad=UNKNOWN_COLOUR)  # unknown cells
    image = ax.imshow(shown, origin="lower", cmap=cmap, vmin=0.0, vmax=1.0, extent=grid.extent,
                      interpolation="nearest")
    if truth is not None and truth.shape == shown.shape and (truth == OCCUPIED).any():
        ax.contour((truth == OCCUPIED).astype(float), levels=[0.5], colors=WALL_COLOUR,
                   linewidths=0.6, origin="lower", extent=grid.extent)
    return image


def grid_figure(grid: ProbabilityGrid, title: str = "",
                blueprint: Blueprint | None = None) -> Figure:
    """One grid on axes in metres of the map frame (``grid.extent``), with a P(occupied)
    colour bar; the walls of ``blueprint`` outlined in red when one is given."""
    truth = None
    if blueprint is not None:
        from analysis.align import blueprint_on

        truth = blueprint_on(blueprint, grid.frame)
    f = grid.frame
    aspect = (f.height / f.width) if f.width else 1.0
    figure = _new_figure(6.0, min(12.0, max(2.5, 5.0 * aspect + 0.6)))
    ax = figure.subplots()
    image = _draw_grid(ax, grid, truth)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title, fontsize=10)
    figure.colorbar(image, ax=ax, label="P(occupied)", shrink=0.8)
    return figure


def map_panel(grids: Mapping[str, ProbabilityGrid], truth: np.ndarray,
              title: str = "") -> Figure:
    """The grids side by side (P(occupied), white free, black occupied, grey unknown), the
    blueprint's walls (``truth``, its raster on the grids' frame) outlined in red over each."""
    names = list(grids)
    if not names:
        raise DflogError("map panel: no grid to draw")
    columns = min(4, len(names))
    rows = -(-len(names) // columns)
    figure = _new_figure(3.2 * columns, 3.0 * rows + 0.4)
    axes = figure.subplots(rows, columns, squeeze=False)
    for ax, name in zip(axes.flat, names, strict=False):
        _draw_grid(ax, grids[name], truth)
        ax.set_title(name, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    if title:
        figure.suptitle(title, fontsize=10)
    return figure


# The colour of each verdict of analysis.stats: green a better, red b better, blue a tie
# shown within the margin, grey nothing shown.
VERDICT_COLOURS = {"a better": "#2ca02c", "b better": "#d62728", "equivalent": "#1f77b4",
                   "inconclusive": "#7f7f7f"}


def paired_plot(pairs: pl.DataFrame) -> Figure:
    """One row per (pair, metric): the mean a - b of the room means and its room-clustered
    interval, signed by the metric's sense so that right of zero always means a is better, and
    coloured by the pair's verdict (``VERDICT_COLOURS``); exploratory pairs marked "(expl.)"."""
    from matplotlib.lines import Line2D

    rows = list(pairs.iter_rows(named=True))
    if not rows:
        raise DflogError("paired plot: the study names no pair to plot")
    metrics = list(dict.fromkeys(r["metric"] for r in rows))
    figure = _new_figure(2.6 * len(metrics) + 2.2, 0.42 * len(rows) / len(metrics) + 1.2)
    axes = figure.subplots(1, len(metrics), squeeze=False, sharey=True)
    for ax, metric in zip(axes.flat, metrics, strict=True):
        mine = [r for r in rows if r["metric"] == metric]
        sense = metric_sense().get(metric, 1) or 1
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
    handles = [Line2D([], [], marker="o", linestyle="", color=colour, label=name)
               for name, colour in VERDICT_COLOURS.items()]
    figure.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8,
                  frameon=False)
    figure.suptitle("paired difference of room means, 95% room-clustered interval (right of 0: "
                    "a better)",
                    fontsize=10, y=1.0 + 0.5 / figure.get_figheight())
    return figure


def block_means(blocks: pl.DataFrame, configurations: list[str]) -> Figure:
    """Table 1's blocks: per block, the mean probability of each configuration's map averaged
    over the recordings (bars) with the truth marked (occupied 1, free 0)."""
    if blocks.height == 0:
        raise DflogError("block means: no sample block to plot")
    keys = list(dict.fromkeys(zip(blocks["environment"], blocks["sample"], strict=True)))
    width = 0.8 / max(1, len(configurations))
    figure = _new_figure(max(6.0, 0.55 * len(keys) * len(configurations) / 2), 3.4)
    ax = figure.subplots()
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
    return figure


def comparison_figure(comparison: Comparison, labels: tuple[str, str]) -> Figure:
    """Both maps of ``dflog compare`` on the first one's frame and their differences: occupied
    in both black, only in A red, only in B blue, free or known to one white, unknown to both
    grey."""
    from matplotlib.colors import ListedColormap

    a, b = comparison.a, comparison.b
    occupied_a, occupied_b = a.trinary().data == OCCUPIED, b.trinary().data == OCCUPIED
    # 0 unknown to both, 1 free in both or a free/unknown mix, 2 both, 3 only A, 4 only B
    classes = np.where(a.known | b.known, 1, 0)
    classes[occupied_a & occupied_b] = 2
    classes[occupied_a & ~occupied_b] = 3
    classes[occupied_b & ~occupied_a] = 4
    colours = ListedColormap([UNKNOWN_COLOUR, "#ffffff", "#000000", WALL_COLOUR, "#1f77b4"])
    figure = _new_figure(11, 3.9)
    axes = figure.subplots(1, 3)
    for ax, grid, label in ((axes[0], a, labels[0]), (axes[1], b, labels[1])):
        _draw_grid(ax, grid, None)
        ax.set_title(label, fontsize=9)
    axes[2].imshow(classes, origin="lower", cmap=colours, vmin=-0.5, vmax=4.5,
                   extent=a.extent, interpolation="nearest")
    iou = comparison.values["occupied_iou_k1"]
    axes[2].set_title(f"black both, red A only, blue B only (IoU k=1 {iou:.3f})", fontsize=9)
    for ax in axes:
        ax.set_xlabel("x (m)")
        ax.set_aspect("equal")
    axes[0].set_ylabel("y (m)")
    return figure
