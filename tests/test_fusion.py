"""Fusion rules on hand grids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.fusion import fuse
from analysis.options import FUSION_RULES
from dflog.errors import ConfigError, DflogError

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


@pytest.mark.parametrize("rule", FUSION_RULES)
def test_grids_of_any_memory_order_fuse_cell_by_cell(rule: str) -> None:
    flat = fuse(SONAR, SONAR_KNOWN, LASER, LASER_KNOWN, rule)
    as_grid = [np.asfortranarray(a.reshape(2, 3)) for a in (SONAR, SONAR_KNOWN, LASER,
                                                             LASER_KNOWN)]
    prob, known = fuse(*as_grid, rule)
    assert prob.shape == known.shape == (2, 3)
    assert prob.reshape(-1).tolist() == flat[0].tolist()
    assert known.reshape(-1).tolist() == flat[1].tolist()


def test_bayes_trust_lets_the_trusted_sensor_win_a_hard_disagreement() -> None:
    sonar = np.array([1.0, 1.0, 0.0, 0.6, 1.0])
    laser = np.array([0.0, 1.0, 1.0, 0.5, 0.3])
    sonar_known = np.array([True, True, True, True, True])
    laser_known = np.array([True, True, True, True, False])
    prob, known = fuse(sonar, sonar_known, laser, laser_known, "bayes-trust",
                       sonar_trust=(0.2, 0.8), laser_trust=(0.02, 0.98))
    # sonar 1 -> 0.8 (odds 4), laser 0 -> 0.02 (odds 1/49): 4/49 -> 4/53, not 0.5.
    # agreeing 1s: odds 4 * 49 = 196 -> 196/197; sonar 0 (odds 1/4) against laser 1: 49/4 ->
    # 49/53; 0.6 inside both bounds with a laser 0.5: 0.6; a sonar-only 1: its bound 0.8.
    np.testing.assert_allclose(prob, [4 / 53, 196 / 197, 49 / 53, 0.6, 0.8], atol=1e-12)
    assert known.all()
    plain, _ = fuse(sonar, sonar_known, laser, laser_known, "bayes")
    assert plain[0] == pytest.approx(0.5, abs=1e-12)  # equal epsilons cancel the same cell
    with pytest.raises(DflogError, match="sonar_trust"):
        fuse(sonar, sonar_known, laser, laser_known, "bayes-trust", sonar_trust=(0.6, 0.8))


def test_layered_stacks_the_laser_over_the_sonar() -> None:
    # The top layer (laser) covers the bottom one (sonar) wherever it observed the cell, even
    # a hard 0 over a sonar 1; a cell the laser never saw shows the sonar.
    prob, _ = fuse(np.array([1.0, 1.0]), np.array([True, True]), np.array([0.0, 0.0]),
                   np.array([True, False]), "layered")
    assert prob.tolist() == [0.0, 1.0]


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
    with pytest.raises(ConfigError, match="expected one of bayes, bayes-trust, max, layered"):
        fuse(SONAR, SONAR_KNOWN, LASER, LASER_KNOWN, "mean")
    with pytest.raises(DflogError, match="shapes"):
        fuse(SONAR, SONAR_KNOWN, LASER[:3], LASER_KNOWN[:3], "max")
