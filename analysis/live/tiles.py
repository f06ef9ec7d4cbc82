"""An LGM that grows with the robot: log-odds in fixed-size square tiles, each allocated the
first time a reading touches it, so a live session needs no extent in advance and holds memory
for the area seen only.

A reading is applied on a window of whole tiles around the sensor (every cell within the
sensor's maximum range): the window's cells are gathered from the tiles (zeros where none is
yet), updated by the same kernels as an offline LGM (``analysis.lgm.LogOddsGrid``, eq. 2-5, 8),
and written back; a tile comes into being only when the update touched one of its cells. The
cost of a reading is bounded by its window, whatever the size of the map: nothing is ever
reallocated or copied as the map grows.

Tiles lie on the lattice of ``anchor`` (a cell corner): cell (col, row) spans x from
``anchor_x + col * resolution``. An offline build whose frame lies on the same lattice (the
blueprint's frame, the given extent, or the origin on the resolution, ``analysis.rebuild.plan``)
has the same cells, so ``dense(frame)`` of the live grid equals its LGM cell by cell.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from analysis.lgm import LogOddsGrid, probability
from dflog.world.blueprint import GridFrame

if TYPE_CHECKING:
    from analysis.sensor_model import SensorModel

TILE_CELLS = 64  # 64 x 64 cells: 3.2 m square at 5 cm, 48 KiB of log-odds and counts


class TiledLogOddsGrid:
    """One sensor's LGM on tiles of ``TILE_CELLS`` cells a side; ``add_reading`` takes what
    ``LogOddsGrid.add_reading`` takes (the build's feeds drive either)."""

    def __init__(self, anchor_x: float, anchor_y: float, resolution: float,
                 clamp: tuple[float, float] | None = None) -> None:
        self.anchor_x, self.anchor_y, self.resolution = anchor_x, anchor_y, resolution
        self.clamp = clamp
        # (tile row, tile col) -> (log-odds float64, update counts int32), TILE x TILE each
        self.tiles: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._windows: dict[tuple[int, int], LogOddsGrid] = {}  # by shape, reused

    @property
    def nbytes(self) -> int:
        """Memory held by the tiles."""
        return sum(lo.nbytes + n.nbytes for lo, n in self.tiles.values())

    def add_reading(self, model: SensorModel, x: float, y: float, yaw: float,
                    reading: Any) -> None:
        """One reading (``LogOddsGrid.add_reading``), on the window of tiles within the model's
        maximum range."""
        window, tiles = self._gather(x, y, model.max_range)
        model.update(window, x, y, yaw, reading)
        self._scatter(window, tiles)

    def _gather(self, x: float, y: float, reach: float,
                ) -> tuple[LogOddsGrid, tuple[int, int, int, int]]:
        """The window of whole tiles holding every cell within ``reach`` (m) of (x, y), filled
        from the tiles; returns it with its tile span (row0, col0, rows, cols)."""
        span = TILE_CELLS * self.resolution
        reach += self.resolution  # a cell whose centre is in reach may lie a cell beyond it
        if not (math.isfinite(x) and math.isfinite(y)):
            x = y = 0.0  # the LGM refuses the pose itself, with its message
        row0 = math.floor((y - reach - self.anchor_y) / span)
        col0 = math.floor((x - reach - self.anchor_x) / span)
        rows = math.floor((y + reach - self.anchor_y) / span) - row0 + 1
        cols = math.floor((x + reach - self.anchor_x) / span) - col0 + 1
        window = self._windows.get((rows, cols))
        if window is None:
            frame = GridFrame(0.0, 0.0, self.resolution, cols * TILE_CELLS, rows * TILE_CELLS)
            window = self._windows[(rows, cols)] = LogOddsGrid(frame, self.clamp)
        window.frame = GridFrame(self.anchor_x + col0 * span, self.anchor_y + row0 * span,
                                 self.resolution, cols * TILE_CELLS, rows * TILE_CELLS)
        t = TILE_CELLS
        for i in range(rows):
            for j in range(cols):
                tile = self.tiles.get((row0 + i, col0 + j))
                cells = (slice(i * t, (i + 1) * t), slice(j * t, (j + 1) * t))
                if tile is None:
                    window.logodds[cells] = 0.0
                    window.updates[cells] = 0
                else:
                    window.logodds[cells], window.updates[cells] = tile
        return window, (row0, col0, rows, cols)

    def _scatter(self, window: LogOddsGrid, span: tuple[int, int, int, int]) -> None:
        row0, col0, rows, cols = span
        t = TILE_CELLS
        for i in range(rows):
            for j in range(cols):
                cells = (slice(i * t, (i + 1) * t), slice(j * t, (j + 1) * t))
                key = (row0 + i, col0 + j)
                tile = self.tiles.get(key)
                if tile is not None:
                    tile[0][...], tile[1][...] = window.logodds[cells], window.updates[cells]
                elif window.updates[cells].any():
                    self.tiles[key] = (window.logodds[cells].copy(),
                                       window.updates[cells].copy())

    def bounds(self) -> GridFrame | None:
        """The frame of the tiles' bounding box on the lattice, None before any reading."""
        if not self.tiles:
            return None
        keys = np.array(list(self.tiles))
        (row0, col0), (row1, col1) = keys.min(axis=0), keys.max(axis=0)
        span = TILE_CELLS * self.resolution
        return GridFrame(self.anchor_x + int(col0) * span, self.anchor_y + int(row0) * span,
                         self.resolution, int(col1 - col0 + 1) * TILE_CELLS,
                         int(row1 - row0 + 1) * TILE_CELLS)

    def dense(self, frame: GridFrame) -> tuple[np.ndarray, np.ndarray]:
        """(log-odds, update counts) on ``frame``, which must lie on this grid's lattice at its
        resolution; cells outside every tile are 0 and 0."""
        col_offset = round((frame.origin_x - self.anchor_x) / self.resolution)
        row_offset = round((frame.origin_y - self.anchor_y) / self.resolution)
        logodds = np.zeros((frame.height, frame.width))
        updates = np.zeros((frame.height, frame.width), np.int32)
        t = TILE_CELLS
        for (tile_row, tile_col), (tile_logodds, tile_updates) in self.tiles.items():
            r0, c0 = tile_row * t - row_offset, tile_col * t - col_offset  # in the frame
            rs, cs = max(r0, 0), max(c0, 0)
            re, ce = min(r0 + t, frame.height), min(c0 + t, frame.width)
            if rs < re and cs < ce:
                logodds[rs:re, cs:ce] = tile_logodds[rs - r0:re - r0, cs - c0:ce - c0]
                updates[rs:re, cs:ce] = tile_updates[rs - r0:re - r0, cs - c0:ce - c0]
        return logodds, updates

    def layer(self, frame: GridFrame) -> tuple[np.ndarray, np.ndarray]:
        """(P(occupied), known) on ``frame``, as ``LogOddsGrid.probability`` and ``known``."""
        logodds, updates = self.dense(frame)
        return probability(logodds), updates > 0
