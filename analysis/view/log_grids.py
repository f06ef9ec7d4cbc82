"""Grids over time: the six maps as compact images placed in the world, the blueprint and its
overlays, the fused map in 3D, and the metrics of each snapshot.

A grid goes in as a ``SegmentationImage`` of u8 class ids, one byte per cell: class k (0..100)
is k percent occupied (``ProbabilityGrid.occupancy``), drawn grey from white (free) to black
(occupied); ``UNKNOWN_CLASS`` is a cell without evidence, drawn in a distinct blue. The image's
row 0 is the grid's top row (largest y), so a planar transform puts pixel (u, v) on the cell
whose lower-left corner is (origin_x + u res, origin_y + (H - 1 - v) res).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from analysis.match import match_bits
from analysis.outputs import ProbabilityGrid
from analysis.table1 import CONVENTIONAL_GRID, DF_GRID, table1_rows
from analysis.view.layout import (
    BLUEPRINT_CELLS,
    BLUEPRINT_WALLS,
    FUSED_3D_BLUEPRINT,
    FUSED_3D_CELLS,
    LEGEND_NAMES,
    TABLE1_LABELS,
    WORLD,
    Clock,
    map_blueprint,
    map_cells,
    match_series,
    table1_series,
    world_to_view,
)
from dflog.errors import DflogError
from dflog.world.blueprint import Blueprint, GridFrame

UNKNOWN_CLASS = 101
UNKNOWN_COLOUR = (58, 92, 150)
# The overlay is drawn see-through, so the map's own wall cells stay visible under it.
MATERIAL_COLOURS = {"wall": (255, 140, 0, 210), "glass": (0, 200, 230, 210),
                    "absorbent": (230, 80, 200, 210), "obstacle": (240, 220, 40, 210)}
OVERLAY_RADIUS = rr.components.Radius.ui_points(1.25)
# Figure 5(d): an occupied cell's box is this tall (m) at probability 1.
FULL_HEIGHT_M = 0.5
MAX_3D_UPDATES = 60  # the boxes are the bulkiest per-snapshot data: at most this many updates
GRID_DRAW_ORDER = -10.0
SERIES_COLOURS = {"sonar": (70, 150, 255), "laser": (240, 70, 70), "conventional": (160, 160, 160),
                  "df_sonar": (120, 200, 255), "df_laser": (255, 150, 120), "fused": (90, 220, 90)}
# One hue per sample block; its conventional mean is drawn at half the brightness of its DF mean.
BLOCK_PALETTE = ((90, 220, 90), (255, 170, 50), (80, 170, 255), (240, 90, 200), (240, 230, 80),
                 (80, 230, 220))


def class_context() -> rr.AnnotationContext:
    """Colours and labels of the grid classes: grey by probability, and unknown."""
    classes = [(k, f"P(occupied) = {k / 100:.2f}", (round(255 * (1 - k / 100)),) * 3)
               for k in range(101)]
    classes.append((UNKNOWN_CLASS, "unknown (no evidence)", UNKNOWN_COLOUR))
    return rr.AnnotationContext(classes)


def grid_classes(grid: ProbabilityGrid) -> np.ndarray:
    """u8 [H, W] class image of a grid, top row first: percent occupied, or UNKNOWN_CLASS."""
    occupancy = grid.occupancy()
    classes = np.where(occupancy < 0, UNKNOWN_CLASS, occupancy).astype(np.uint8)
    return np.ascontiguousarray(classes[::-1])


def raster_classes(raster: np.ndarray) -> np.ndarray:
    """u8 [H, W] class image of a blueprint raster (-1 / 0 / 100), top row first."""
    classes = np.where(raster < 0, UNKNOWN_CLASS, raster).astype(np.uint8)
    return np.ascontiguousarray(classes[::-1])


def image_placement(frame: GridFrame) -> rr.Transform3D:
    """Pixels of a ``grid_classes`` image onto metres: flip rows about x, scale, translate."""
    top = frame.origin_y + frame.height * frame.resolution
    return rr.Transform3D(translation=(frame.origin_x, top, 0.0),
                          rotation_axis_angle=rr.RotationAxisAngle(axis=(1, 0, 0), degrees=180),
                          scale=frame.resolution)


def log_grid_frames(stream: rr.RecordingStream, frame: GridFrame, grids: Sequence[str]) -> None:
    """Static: the world's placement in the views, the class colours (for everything under
    /world) and each grid's placement."""
    stream.log(WORLD, world_to_view(), class_context(), static=True)
    for name in grids:
        stream.log(map_cells(name), image_placement(frame), static=True)


def log_snapshot_grids(stream: rr.RecordingStream, clock: Clock, stamp_ns: int,
                       grids: dict[str, ProbabilityGrid]) -> None:
    """Every grid of one snapshot, at the snapshot's time."""
    clock.set(stream, stamp_ns)
    for name, grid in grids.items():
        stream.log(map_cells(name), rr.SegmentationImage(grid_classes(grid), opacity=1.0,
                                                         draw_order=GRID_DRAW_ORDER))


def fused_boxes(grid: ProbabilityGrid) -> rr.Boxes3D:
    """Figure 5(d): a box on every occupied cell (P > 0.5), as tall as FULL_HEIGHT_M times its
    probability, coloured from amber (0.5) to deep red (1)."""
    frame = grid.frame
    rows, cols = np.nonzero(grid.known & (grid.prob > 0.5))
    prob = grid.prob[rows, cols]
    x, y = frame.cell_centre(cols, rows)
    half_height = FULL_HEIGHT_M * prob / 2
    half = frame.resolution / 2
    centres = np.column_stack([x, y, half_height]).astype(np.float32)
    half_sizes = np.column_stack([np.full_like(prob, half), np.full_like(prob, half),
                                  half_height]).astype(np.float32)
    strength = (prob - 0.5) * 2  # 0 at P = 0.5, 1 at P = 1
    colours = np.column_stack([255 - 75 * strength, 190 - 170 * strength,
                               40 - 20 * strength]).astype(np.uint8)
    return rr.Boxes3D(centers=centres, half_sizes=half_sizes, colors=colours,
                      fill_mode="solid")


def log_fused_3d(stream: rr.RecordingStream, clock: Clock, stamp_ns: int,
                 grid: ProbabilityGrid) -> None:
    clock.set(stream, stamp_ns)
    stream.log(FUSED_3D_CELLS, fused_boxes(grid))


def every_nth_for_3d(snapshots: int) -> int:
    """Snapshot stride of the 3D view's updates (the last snapshot is always drawn)."""
    return max(1, -(-snapshots // MAX_3D_UPDATES))


# -- the blueprint ------------------------------------------------------------------------------


def wall_strips(blueprint: Blueprint) -> tuple[list[np.ndarray], list[tuple[int, ...]]]:
    """Each feature as a polyline (a polygon closed back to its start) and its material colour."""
    strips, colours = [], []
    for feature in blueprint.features:
        points = feature.points
        if feature.kind == "polygon":
            points = np.vstack([points, points[:1]])
        strips.append(points.astype(np.float32))
        colours.append(MATERIAL_COLOURS.get(feature.material, MATERIAL_COLOURS["wall"]))
    return strips, colours


def _overlay(blueprint: Blueprint, frame: GridFrame, raster: np.ndarray
             ) -> rr.LineStrips2D | rr.Points2D:
    """The walls as line strips, or the occupied cells as points for a raster-only blueprint."""
    if blueprint.features:
        strips, colours = wall_strips(blueprint)
        return rr.LineStrips2D(strips, colors=colours, radii=OVERLAY_RADIUS, draw_order=5.0)
    rows, cols = np.nonzero(raster == 100)
    x, y = frame.cell_centre(cols, rows)
    return rr.Points2D(np.column_stack([x, y]), colors=MATERIAL_COLOURS["wall"],
                       radii=OVERLAY_RADIUS, draw_order=5.0)


def log_blueprint(stream: rr.RecordingStream, blueprint: Blueprint, frame: GridFrame,
                  raster: np.ndarray, grids: Sequence[str]) -> None:
    """Static: the blueprint ``raster`` (-1/0/100, ``blueprint_on`` the build's frame), its
    walls, the overlay entity of each grid's view and the walls on the 3D view's floor."""
    stream.log(BLUEPRINT_CELLS, image_placement(frame), static=True)
    stream.log(BLUEPRINT_CELLS, rr.SegmentationImage(raster_classes(raster), opacity=1.0,
                                                     draw_order=GRID_DRAW_ORDER), static=True)
    overlay = _overlay(blueprint, frame, raster)
    stream.log(BLUEPRINT_WALLS, overlay, static=True)
    for name in grids:
        stream.log(map_blueprint(name), overlay, static=True)
    if blueprint.features:
        strips, colours = wall_strips(blueprint)
        floor = [np.column_stack([s, np.zeros(len(s), np.float32)]) for s in strips]
        stream.log(FUSED_3D_BLUEPRINT, rr.LineStrips3D(floor, colors=colours,
                                                       radii=OVERLAY_RADIUS), static=True)


# -- metrics as the map grows -------------------------------------------------------------------


class MetricSeries:
    """MATCH of every grid and the Table 1 block means at each snapshot, sent as time series.

    ``truth`` is the blueprint raster on the grids' ``frame``. Table 1 needs the blueprint's
    sample blocks inside the grid; ``table1_problem`` says why it is not drawn otherwise.
    """

    def __init__(self, blueprint: Blueprint, truth: np.ndarray, frame: GridFrame,
                 source: str) -> None:
        self.blueprint, self.truth, self.frame, self.source = blueprint, truth, frame, source
        self.stamps: list[int] = []
        self.match: dict[str, list[float]] = {}
        self.table1: dict[tuple[str, str], list[float]] = {}
        self.table1_problem = self._table1_problem()

    def _table1_problem(self) -> str | None:
        if not self.blueprint.samples:
            return f"blueprint {self.blueprint.name!r} has no sample blocks: no Table 1 series"
        empty = np.zeros((self.frame.height, self.frame.width))
        try:
            self._table1_rows(empty, empty)
        except DflogError as error:
            return f"Table 1 not drawn: {error}"
        return None

    def _table1_rows(self, conventional: np.ndarray, fused: np.ndarray) -> list[dict]:
        return table1_rows(self.source, self.blueprint.name, conventional, fused, self.frame,
                           self.blueprint.samples, self.blueprint.frame)

    def add(self, stamp_ns: int, grids: dict[str, ProbabilityGrid]) -> None:
        self.stamps.append(stamp_ns)
        for name, grid in grids.items():
            self.match.setdefault(name, []).append(match_bits(grid.prob, self.truth))
        if self.table1_problem is not None:
            return
        rows = self._table1_rows(grids[CONVENTIONAL_GRID].prob, grids[DF_GRID].prob)
        for row in rows:
            for which, key in (("conventional", "conventional_mean"), ("df", "df_mean")):
                self.table1.setdefault((str(row["sample"]), which), []).append(
                    float(row[key]))

    def send(self, stream: rr.RecordingStream, clock: Clock) -> None:
        """Every series at once, with its name and colour."""
        if not self.stamps:
            return
        indexes = clock.columns(np.array(self.stamps, np.int64))
        for name, values in self.match.items():
            path = match_series(name)
            stream.log(path, rr.SeriesLines(names=LEGEND_NAMES[name],
                                            colors=SERIES_COLOURS[name]), static=True)
            stream.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=values))
        if self.table1_problem is not None:
            return
        blocks = [sample.name for sample in self.blueprint.samples]
        for (block, which), values in self.table1.items():
            path = table1_series(block, which)
            hue = BLOCK_PALETTE[blocks.index(block) % len(BLOCK_PALETTE)]
            colour = tuple(c // 2 for c in hue) if which == "conventional" else hue
            stream.log(path, rr.SeriesLines(names=f"{block} {TABLE1_LABELS[which]}",
                                            colors=colour),
                       static=True)
            stream.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=values))
