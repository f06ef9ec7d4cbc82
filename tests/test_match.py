"""MATCH score, against hand-computed values."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from analysis.match import match_bits, match_grids
from dflog.errors import DflogError
from dflog.world.blueprint import GridFrame, MapGrid, blueprint_from_grid


def test_hand_computed_mean_over_known_cells() -> None:
    prob = np.array([[0.5, 0.9], [0.2, 0.3]])
    truth = np.array([[100, 100], [0, -1]], dtype=np.int8)
    # occupied 0.5 -> 1 + log2 .5 = 0; occupied .9 -> 1 + log2 .9 = 0.847997;
    # free .2 -> 1 + log2 .8 = 0.678072; the unknown cell is not scored
    assert match_bits(prob, truth) == pytest.approx((0.0 + 0.847997 + 0.678072) / 3, abs=1e-6)


def test_clamped_extremes() -> None:
    truth = np.array([[100]], dtype=np.int8)
    assert match_bits(np.array([[0.0]]), truth) == pytest.approx(1 + math.log2(0.001))
    assert match_bits(np.array([[0.0]]), truth) == pytest.approx(-8.965784, abs=1e-6)
    assert match_bits(np.array([[1.0]]), truth) == pytest.approx(0.998557, abs=1e-6)
    free = np.array([[0]], dtype=np.int8)
    assert match_bits(np.array([[0.0]]), free) == pytest.approx(0.998557, abs=1e-6)


def test_knowing_nothing_scores_zero() -> None:
    truth = np.array([[0, 100, 0], [100, -1, 0]], dtype=np.int8)
    assert match_bits(np.full((2, 3), 0.5), truth) == 0.0


def test_no_known_cell_is_nan() -> None:
    assert math.isnan(match_bits(np.full((2, 2), 0.7), np.full((2, 2), -1, np.int8)))


def test_frames_must_agree() -> None:
    with pytest.raises(DflogError, match="same grid frame"):
        match_bits(np.zeros((2, 3)), np.zeros((3, 2), np.int8))


def test_match_grids_scores_each_grid_on_the_blueprint_put_on_its_frame() -> None:
    # 0.1 m blueprint from (0, 0): a wall down column 0. The grid's 0.05 m cells from x = 0.05
    # put the wall under grid column 0 of both rows (centres x = 0.075 and y = 0.025, 0.075),
    # the rest free.
    data = np.array([[100, 0, 0], [100, 0, -1]], np.int8)
    blueprint = blueprint_from_grid(MapGrid(data, 0.1, 0.0, 0.0), "tiny")
    frame = GridFrame(0.05, 0.0, 0.05, 4, 2)
    prob = np.full((2, 4), 0.5)
    prob[0, 0] = 0.9
    grids = {"sharp": SimpleNamespace(prob=prob, frame=frame),
             "blank": SimpleNamespace(prob=np.full((2, 4), 0.5), frame=frame)}
    # 8 scored cells; only the wall cell at 0.9 scores: 1 + log2 0.9 = 0.847997.
    assert match_grids(grids, blueprint) == pytest.approx({"sharp": 0.847997 / 8, "blank": 0.0},
                                                          abs=1e-6)
    metres = {"wrong unit": SimpleNamespace(prob=np.full((1, 1), 0.5),
                                            frame=GridFrame(0.0, 0.0, 1.0, 1, 1))}
    with pytest.raises(DflogError, match="differ by a factor 10"):
        match_grids(metres, blueprint)
