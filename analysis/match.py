"""The MATCH score: how many bits a map gets right about the blueprint, per known cell.

MATCH = mean over the blueprint's known cells (free 0 or occupied 100) of 1 + log2 p, where p is
the probability the map gives to the cell's true state: P(occupied) on an occupied cell,
1 - P(occupied) on a free one, clamped to [0.001, 0.999] so that one certainly wrong cell costs a
bounded 1 + log2(0.001) = -8.97 instead of minus infinity. A perfect map scores 0.9986 (the
clamp), a map that knows nothing (0.5 everywhere) scores exactly 0, and a map worse than knowing
nothing scores below 0.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import numpy as np

from analysis.align import blueprint_on
from dflog.errors import DflogError
from dflog.world.blueprint import FREE, OCCUPIED, Blueprint, GridFrame

MATCH_CLAMP = (0.001, 0.999)


class Grid(Protocol):
    """A probability map on a grid frame (``analysis.ProbabilityGrid``)."""

    prob: np.ndarray
    frame: GridFrame


def match_bits(prob: np.ndarray, truth: np.ndarray) -> float:
    """MATCH of ``prob`` (P(occupied) per cell) against ``truth`` (blueprint raster on the same
    frame: -1 unknown / 0 free / 100 occupied; other values are not scored); NaN when the
    blueprint knows no cell."""
    prob, truth = np.asarray(prob), np.asarray(truth)
    if prob.shape != truth.shape:
        raise DflogError(f"MATCH: map of {prob.shape[0]} x {prob.shape[1]} cells against a "
                         f"blueprint of {truth.shape[0]} x {truth.shape[1]}: expected the same "
                         "grid frame (resample the blueprint onto the map first)")
    occupied, free = truth == OCCUPIED, truth == FREE
    scored = int(occupied.sum() + free.sum())
    if scored == 0:
        return float("nan")
    p = np.clip(prob.astype(np.float64), *MATCH_CLAMP)
    bits = np.log2(p[occupied]).sum() + np.log2(1.0 - p[free]).sum()
    return float(1.0 + bits / scored)


def match_grids(grids: Mapping[str, Grid], blueprint: Blueprint) -> dict[str, float]:
    """MATCH of each grid against the blueprint put on its frame (``analysis.align.blueprint_on``;
    blueprint cells outside the grid are not scored)."""
    truths: dict[GridFrame, np.ndarray] = {}
    for grid in grids.values():
        if grid.frame not in truths:
            truths[grid.frame] = blueprint_on(blueprint, grid.frame)
    return {name: match_bits(grid.prob, truths[grid.frame]) for name, grid in grids.items()}
