"""The raster operations a build uses without scipy equal scipy.ndimage's, on random grids."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from dflog.world.raster import box_dilation, region_of

SHAPES = [(1, 1), (1, 9), (9, 1), (2, 2), (13, 17), (40, 31), (64, 64)]


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("density", [0.2, 0.45, 0.6, 0.9])
def test_the_region_of_a_cell_is_scipys_4_connected_component(shape, density) -> None:
    rng = np.random.default_rng(hash((shape, density)) % 2**32)
    for _ in range(20):
        free = rng.random(shape) < density
        labels, _ = ndimage.label(free)  # 4-connected: the default cross
        row, col = rng.integers(shape[0]), rng.integers(shape[1])
        expected = (labels == labels[row, col]) if free[row, col] else np.zeros(shape, bool)
        assert np.array_equal(region_of(free, row, col), expected)


def test_a_winding_corridor_is_one_region() -> None:
    free = np.zeros((9, 9), bool)
    free[1, 1:8] = free[1:8, 7] = free[7, 1:8] = free[3:8, 1] = free[3, 1:6] = True
    free[5, 3:6] = free[4, 5] = True  # a spiral's arms, joined only at their ends
    assert np.array_equal(region_of(free, 5, 3), free)
    assert not region_of(free, 0, 0).any()  # a wall cell has no region


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5, 7])
@pytest.mark.parametrize("shape", SHAPES)
def test_box_dilation_is_scipys_binary_dilation(k, shape) -> None:
    rng = np.random.default_rng(k * 1000 + shape[0] * 37 + shape[1])
    for density in (0.02, 0.2, 0.7):
        mask = rng.random(shape) < density
        expected = ndimage.binary_dilation(mask, structure=np.ones((k, k), bool))
        assert np.array_equal(box_dilation(mask, k), expected)


def test_box_dilation_refuses_an_empty_box() -> None:
    with pytest.raises(ValueError, match="k = 0, expected k >= 1"):
        box_dilation(np.ones((3, 3), bool), 0)
