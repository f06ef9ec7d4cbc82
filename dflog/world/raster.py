"""Two raster operations every build needs: the region of free cells 4-connected to a cell (a
blueprint's floor) and the dilation by a k x k box (the laser-confirmed baseline).

Written out rather than taken from ``scipy.ndimage`` (``label``, ``binary_dilation``), which is
what they equal (``tests/test_raster.py`` holds them to it): importing scipy.ndimage takes
0.35-0.5 s, its array-API machinery, a fifth of a cold ``dflog build`` of a shipped room once
the kernels are compiled ahead of time. The commands that measure maps still use scipy.
"""

from __future__ import annotations

import numpy as np


def region_of(free: np.ndarray, row: int, col: int) -> np.ndarray:
    """bool [H, W]: the cells of ``free`` 4-connected to (row, col) through ``free`` cells
    (none when that cell is not free); ``scipy.ndimage.label``'s component of the cell.

    Row by row as runs of free cells: two runs of neighbouring rows touch when their columns
    overlap, and the region is the runs reached from the cell's own, so the work grows with the
    runs, not the cells."""
    height, width = free.shape
    region = np.zeros((height, width), bool)
    if not free[row, col]:
        return region
    edges = np.diff(np.pad(free, ((0, 0), (1, 1))).astype(np.int8), axis=1)
    run_rows, starts = np.nonzero(edges == 1)
    ends = np.nonzero(edges == -1)[1]  # exclusive; row-major like the starts
    first = np.searchsorted(run_rows, np.arange(height + 1))  # row r's runs: first[r]:first[r+1]
    seed = int(np.flatnonzero((run_rows == row) & (starts <= col) & (ends > col))[0])
    reached, stack = {seed}, [seed]
    while stack:
        run = stack.pop()
        r, lo, hi = int(run_rows[run]), int(starts[run]), int(ends[run])
        region[r, lo:hi] = True
        for other in (r - 1, r + 1):
            if 0 <= other < height:
                for k in range(first[other], first[other + 1]):
                    if starts[k] < hi and ends[k] > lo and k not in reached:
                        reached.add(k)
                        stack.append(k)
    return region


def box_dilation(mask: np.ndarray, k: int) -> np.ndarray:
    """bool: ``mask`` dilated by a k x k box, ``scipy.ndimage.binary_dilation(mask,
    np.ones((k, k)))`` (the box's centre at index k // 2, nothing beyond the border)."""
    if k < 1:
        raise ValueError(f"box dilation: k = {k}, expected k >= 1")
    grown = np.asarray(mask, bool)
    centre = k // 2
    for axis in (0, 1):
        n = grown.shape[axis]
        out = np.zeros_like(grown)
        for shift in range(centre - k + 1, centre + 1):  # out[i] |= grown[i + shift]
            if abs(shift) >= n:
                continue
            into = [slice(None)] * grown.ndim
            take = [slice(None)] * grown.ndim
            into[axis] = slice(max(-shift, 0), n - max(shift, 0))
            take[axis] = slice(max(shift, 0), n - max(-shift, 0))
            out[tuple(into)] |= grown[tuple(take)]
        grown = out
    return grown
