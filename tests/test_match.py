"""MATCH score, against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.match import match_bits
from dflog.errors import DflogError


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
