"""The OctoMap reference of the real-data study (docs/real-data.md) and the overlap measure.

The reference reads a CARMEN log itself (FLASER lines only: ranges and the corrected laser pose),
independently of ``dflog import``, and inserts every scan into ``octomap.OcTree(resolution)``
with ``insertPointCloud``: the end points of the beams that returned (``MIN_RANGE_M`` < r < the
log's no-return value, its largest reading, and r < ``FAR_M``) from the log's pose, maximum range
``MAX_RANGE_M``, OctoMap's default sensor model. Its occupied cells are the occupied leaves of
the z = 0 layer (pruned leaves expanded to cells). ``octomap-python`` is a development
dependency: it is imported when a reference is built.

``occupancy_iou`` counts a cell of one map as matched when the other has an occupied cell centre
within (tol + 0.5) cells; matched is the mean of the two directions' counts and the IoU is
matched / (|A| + |B| - matched).
"""

from __future__ import annotations

import gzip
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.outputs import ProbabilityGrid
from dflog.world.blueprint import OCCUPIED_THRESH

MIN_RANGE_M = 0.05
FAR_M = 49.0
MAX_RANGE_M = 30.0


@dataclass(frozen=True)
class FlaserScan:
    """One FLASER line: ranges (m) and the laser's pose (x, y, theta) in the map frame."""

    ranges: np.ndarray
    x: float
    y: float
    theta: float


def read_flaser(path: str | Path) -> list[FlaserScan]:
    """The FLASER lines of a CARMEN log (plain or gzip), in file order."""
    with open(path, "rb") as raw:
        opener = gzip.open if raw.read(2) == b"\x1f\x8b" else open
    scans = []
    with opener(path, "rt", encoding="utf-8", errors="replace") as text:
        for line in text:
            if line.startswith("FLASER "):
                tokens = line.split()
                n = int(tokens[1])
                x, y, theta = (float(v) for v in tokens[2 + n:5 + n])
                scans.append(FlaserScan(np.array(tokens[2:2 + n], float), x, y, theta))
    return scans


def beam_angles(beams: int) -> np.ndarray:
    """Beam angles (rad) of a 180-degree FLASER line: pi / n apart for an even count, pi / (n - 1)
    for an odd one (181 or 361 beams end at +90 degrees)."""
    step = math.pi / beams if beams % 2 == 0 else math.pi / (beams - 1)
    return -math.pi / 2 + np.arange(beams) * step


def point_clouds(scans: list[FlaserScan]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(end points [N, 3], origin [3]) of each scan's returned beams, z = 0."""
    no_return = max(float(scan.ranges.max()) for scan in scans)
    clouds = []
    for scan in scans:
        r = scan.ranges
        keep = (r > MIN_RANGE_M) & (r < no_return) & (r < FAR_M)
        heading = beam_angles(r.size)[keep] + scan.theta
        points = np.stack([scan.x + r[keep] * np.cos(heading), scan.y + r[keep] * np.sin(heading),
                           np.zeros(int(keep.sum()))], axis=1)
        clouds.append((points, np.array([scan.x, scan.y, 0.0])))
    return clouds


def octomap_occupied(clouds: list[tuple[np.ndarray, np.ndarray]],
                     resolution: float = 0.05) -> tuple[np.ndarray, float]:
    """Occupied cell centres [N, 2] (m) of the z = 0 layer of an OcTree built from ``clouds``,
    and the CPU seconds ``insertPointCloud`` took over all of them."""
    import octomap

    tree = octomap.OcTree(resolution)
    started = time.process_time()
    for points, origin in clouds:
        tree.insertPointCloud(points, origin, maxrange=MAX_RANGE_M)
    seconds = time.process_time() - started
    cells = set()
    for leaf in tree.begin_leafs():
        if not tree.isNodeOccupied(leaf):
            continue
        cx, cy, cz = leaf.getCoordinate()
        size = leaf.getSize()
        if not cz - size / 2 <= 1e-6 < cz + size / 2:  # float32 centres: the layer z in [0, res)
            continue
        k = round(size / resolution)
        x0 = math.floor((cx - size / 2) / resolution + 0.5)
        y0 = math.floor((cy - size / 2) / resolution + 0.5)
        cells.update((x0 + i, y0 + j) for i in range(k) for j in range(k))
    index = np.array(sorted(cells), np.float64).reshape(-1, 2)
    return (index + 0.5) * resolution, seconds


def occupied_centres(grid: ProbabilityGrid) -> np.ndarray:
    """Centres [N, 2] (m) of the cells a map_server file of ``grid`` calls occupied (percent /
    100 above ``occupied_thresh``)."""
    percent = grid.occupancy().astype(np.int16)
    rows, cols = np.nonzero(percent / 100.0 > OCCUPIED_THRESH)
    return np.stack(grid.frame.cell_centre(cols, rows), axis=1)


def occupancy_iou(a: np.ndarray, b: np.ndarray, tol_cells: float, resolution: float) -> float:
    """IoU of two occupied sets of cell centres, a cell matched within (tol + 0.5) cells."""
    from scipy.spatial import cKDTree

    if len(a) == 0 or len(b) == 0:
        return 0.0
    radius = (tol_cells + 0.5) * resolution * (1 + 1e-9)
    matched_a = np.isfinite(cKDTree(b).query(a, distance_upper_bound=radius)[0]).sum()
    matched_b = np.isfinite(cKDTree(a).query(b, distance_upper_bound=radius)[0]).sum()
    matched = (matched_a + matched_b) / 2.0
    return float(matched / (len(a) + len(b) - matched))
