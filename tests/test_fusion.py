"""Fusion rules on hand grids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.fusion import FUSION_RULES, fuse
from dflog.errors import DflogError

# Cells: both known (3 of them), only sonar, only laser, neither.
SONAR = np.array([0.8, 0.0, 0.3, 0.7, 0.5, 0.9])
SONAR_KNOWN = np.array([True, True, True, True, False, False])
LASER = np.array([0.6, 1.0, 0.9, 0.5, 0.2, 0.1])
LASER_KNOWN = np.array([True, True, True, False, True, False])


def sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def test_bayes_sums_logodds_with_values_clamped_off_0_and_1() -> None:
    prob, known = fuse(SONAR, SONAR_KNOWN, LASER, LASER_KNOWN, "bayes")
    # 0.8 and 0.6: odds 4 * 1.5 = 6 -> 6/7.  0 and 1 clamp to 1e-3 and 0.999: they cancel.
    expected = [6 / 7, 0.5, sigmoid(logit(0.3) + logit(0.9)), 0.7, 0.2, 0.5]
    np.testing.assert_allclose(prob, expected, atol=1e-12)
    assert known.tolist() == [True, True, True, True, True, False]
    prob, _ = fuse(np.array([1.0]), np.array([True]), np.array([0.5]), np.array([False]),
                   "bayes", epsilon=0.01)
    assert prob[0] == pytest.approx(0.99, abs=1e-12)


def test_max_and_layered() -> None:
    prob, known = fuse(SONAR, SONAR_KNOWN, LASER, LASER_KNOWN, "max")
    np.testing.assert_array_equal(prob, [0.8, 1.0, 0.9, 0.7, 0.2, 0.5])
    prob, known_layered = fuse(SONAR, SONAR_KNOWN, LASER, LASER_KNOWN, "layered")
    np.testing.assert_array_equal(prob, [0.6, 1.0, 0.9, 0.7, 0.2, 0.5])
    assert (known == known_layered).all()


def test_every_rule_keeps_never_observed_cells_at_half() -> None:
    for rule in FUSION_RULES:
        prob, known = fuse(np.full((2, 2), 0.9), np.zeros((2, 2), bool), np.full((2, 2), 0.1),
                           np.zeros((2, 2), bool), rule)
        assert (prob == 0.5).all() and not known.any()


def test_bad_rule_and_shapes() -> None:
    with pytest.raises(DflogError, match="expected one of bayes, max, layered"):
        fuse(SONAR, SONAR_KNOWN, LASER, LASER_KNOWN, "mean")
    with pytest.raises(DflogError, match="shapes"):
        fuse(SONAR, SONAR_KNOWN, LASER[:3], LASER_KNOWN[:3], "max")
