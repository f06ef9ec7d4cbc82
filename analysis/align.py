"""Put a blueprint (the reference map) onto the frame of a built grid.

The blueprint has its own reference grid (origin, resolution); a built map may use another. Both
are placed in world coordinates (ROS convention: row 0 at ``origin_y``, cell (col, row) centred at
``origin + (index + 0.5) * resolution``), so a blueprint raster is resampled onto the map's cells
by nearest neighbour in world coordinates, and a sample block (a rectangle of blueprint cells) is
carried over as the same world rectangle.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from dflog.errors import DflogError
from dflog.world.blueprint import UNKNOWN

# Beyond this ratio of cell sizes one of the two frames is almost certainly in the wrong unit
# (centimetres for metres) or the wrong file; nearest resampling would silently wreck the map.
MAX_RESOLUTION_RATIO = 8.0


class Placed(Protocol):
    """Anything placed in the world like a grid: a GridFrame or a MapGrid."""

    origin_x: float
    origin_y: float
    resolution: float


class Frame(Placed, Protocol):
    """A grid frame with its size in cells (GridFrame)."""

    width: int
    height: int


class Raster(Placed, Protocol):
    """A placed trinary raster (MapGrid)."""

    data: np.ndarray


class Rasterisable(Protocol):
    """Anything with a reference grid that rasterises at a cell size (Blueprint)."""

    frame: Frame

    def rasterise(self, resolution: float | None = None) -> Raster: ...


def _extent(placed: Placed, width: int, height: int) -> tuple[float, float, float, float]:
    res = placed.resolution
    return (placed.origin_x, placed.origin_x + width * res,
            placed.origin_y, placed.origin_y + height * res)


def _describe(extent: tuple[float, float, float, float]) -> str:
    x0, x1, y0, y1 = extent
    return f"x {x0:.3f}..{x1:.3f} m, y {y0:.3f}..{y1:.3f} m"


def check_compatible(source: Placed, source_shape: tuple[int, int], target: Frame,
                     what: str = "blueprint") -> None:
    """Raise DflogError unless ``source`` (``source_shape`` rows x cols) fits onto ``target``.

    The frames must overlap in the world and their cell sizes must be within
    ``MAX_RESOLUTION_RATIO`` of each other.
    """
    for name, placed in ((what, source), ("grid", target)):
        if not (math.isfinite(placed.resolution) and placed.resolution > 0):
            raise DflogError(f"{name} resolution {placed.resolution!r} m: expected a positive "
                             "finite cell size")
    ratio = source.resolution / target.resolution
    if not 1.0 / MAX_RESOLUTION_RATIO <= ratio <= MAX_RESOLUTION_RATIO:
        raise DflogError(
            f"{what} resolution {source.resolution:g} m and grid resolution "
            f"{target.resolution:g} m differ by a factor {max(ratio, 1 / ratio):.3g}: expected at "
            f"most {MAX_RESOLUTION_RATIO:g} (is one of them in the wrong unit?)")
    src = _extent(source, source_shape[1], source_shape[0])
    dst = _extent(target, target.width, target.height)
    overlap_x = min(src[1], dst[1]) - max(src[0], dst[0])
    overlap_y = min(src[3], dst[3]) - max(src[2], dst[2])
    if overlap_x <= 0 or overlap_y <= 0:
        raise DflogError(f"{what} ({_describe(src)}) and grid ({_describe(dst)}) do not overlap: "
                         "expected the same world area (check the origins)")


def resample_nearest(data: np.ndarray, source: Placed, target: Frame,
                     fill: int = UNKNOWN, what: str = "blueprint") -> np.ndarray:
    """``data`` (rows x cols on ``source``) resampled onto ``target`` by nearest neighbour.

    Each target cell takes the value of the source cell containing its centre; target cells
    outside the source get ``fill``. Identical frames return a copy of ``data``.
    """
    check_compatible(source, data.shape, target, what)
    cols = _source_index(target.origin_x, target.resolution, target.width,
                         source.origin_x, source.resolution)
    rows = _source_index(target.origin_y, target.resolution, target.height,
                         source.origin_y, source.resolution)
    inside_cols = (cols >= 0) & (cols < data.shape[1])
    inside_rows = (rows >= 0) & (rows < data.shape[0])
    out = np.full((target.height, target.width), fill, dtype=data.dtype)
    picked = data[np.ix_(rows[inside_rows], cols[inside_cols])]
    out[np.ix_(np.flatnonzero(inside_rows), np.flatnonzero(inside_cols))] = picked
    return out


def _source_index(target_origin: float, target_res: float, count: int,
                  source_origin: float, source_res: float) -> np.ndarray:
    centres = target_origin + (np.arange(count) + 0.5) * target_res
    # Rounding first keeps a centre that lies on a source cell edge (equal frames, shifted by half
    # a cell) from flipping sides with the last bit of floating point.
    return np.floor(np.round((centres - source_origin) / source_res, 9)).astype(np.int64)


def map_block(name: str, row: int, col: int, rows: int, cols: int, source: Placed,
              target: Frame) -> tuple[int, int, int, int]:
    """A block of ``source`` cells as (row, col, rows, cols) of ``target`` (same world rectangle).

    The block covers the target cells whose centres lie inside the rectangle. Raises DflogError
    when the block is empty or does not lie wholly inside the target grid.
    """
    if rows <= 0 or cols <= 0:
        raise DflogError(f"sample block {name}: {rows} x {cols} cells, expected a positive size")
    c0, c1 = _covered(source.origin_x, source.resolution, col, cols,
                      target.origin_x, target.resolution)
    r0, r1 = _covered(source.origin_y, source.resolution, row, rows,
                      target.origin_y, target.resolution)
    if c1 <= c0 or r1 <= r0:
        raise DflogError(f"sample block {name} (row {row}, col {col}, {rows} x {cols} cells) "
                         f"covers no cell of the {target.resolution:g} m grid: expected a block "
                         "at least one grid cell wide")
    if r0 < 0 or c0 < 0 or r1 > target.height or c1 > target.width:
        raise DflogError(
            f"sample block {name} (row {row}, col {col}, {rows} x {cols} blueprint cells) lies "
            f"outside the grid: it needs rows {r0}..{r1 - 1}, cols {c0}..{c1 - 1}, the grid has "
            f"rows 0..{target.height - 1}, cols 0..{target.width - 1}")
    return r0, c0, r1 - r0, c1 - c0


def _covered(source_origin: float, source_res: float, start: int, count: int,
             target_origin: float, target_res: float) -> tuple[int, int]:
    """Half-open range of target indices whose cell centres fall in the source cells' span."""
    low = source_origin + start * source_res
    high = source_origin + (start + count) * source_res
    first = math.ceil(round((low - target_origin) / target_res - 0.5, 9))
    stop = math.ceil(round((high - target_origin) / target_res - 0.5, 9))
    return first, stop


def blueprint_on(blueprint: Rasterisable, frame: Frame) -> np.ndarray:
    """The blueprint raster (-1/0/100) on ``frame``: rasterised at the grid's cell size (so thin
    walls survive), then resampled by nearest neighbour for any shift of origin.

    The blueprint's reference grid and ``frame`` must overlap and have comparable cell sizes
    (``check_compatible``).
    """
    reference = blueprint.frame
    check_compatible(reference, (reference.height, reference.width), frame)
    raster = blueprint.rasterise(frame.resolution)
    return resample_nearest(raster.data, raster, frame)
