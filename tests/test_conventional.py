"""The reconstructed "Stepan approach" (eq. 1) on small hand grids."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.conventional import conventional_map
from analysis.options import ConventionalParams
from dflog.errors import ConfigError, DflogError

ALL = np.ones((5, 5), bool)


def grids(sonar: list[list[float]], laser: list[list[float]]) -> tuple[np.ndarray, ...]:
    return np.array(sonar, float), np.array(laser, float)


def test_laser_occupancy_confirms_sonar_within_the_neighbourhood() -> None:
    # Laser: one occupied cell at (2, 2), free elsewhere except an undecided column 4.
    laser = np.full((5, 5), 0.2)
    laser[2, 2] = 0.9
    laser[:, 4] = 0.5
    # Sonar: a thick wall along row 2 and row 3 (0.7), free elsewhere (0.1).
    sonar = np.full((5, 5), 0.1)
    sonar[2:4, :] = 0.7
    prob, known = conventional_map(sonar, ALL, laser, ALL, ConventionalParams())
    assert known.all()
    expected = np.full((5, 5), 0.15)       # free: mean of laser 0.2 and sonar 0.1
    expected[:, 4] = 0.1                   # laser undecided, sonar free: sonar's 0.1
    expected[2, 2] = 0.8                   # laser 0.9 and sonar 0.7 both occupied
    expected[2:4, 1] = expected[3, 2] = expected[2:4, 3] = 0.7   # sonar confirmed (3 x 3)
    expected[2:4, 0] = 0.2                 # unconfirmed sonar, laser free: free (laser's 0.2)
    expected[2:4, 4] = 0.5                 # unconfirmed sonar, laser undecided: undecided
    np.testing.assert_allclose(prob, expected, atol=1e-12)


def test_labels_output_and_a_wider_neighbourhood() -> None:
    laser = np.full((5, 5), 0.2)
    laser[2, 2] = 0.9
    laser[:, 4] = 0.5
    sonar = np.full((5, 5), 0.1)
    sonar[2:4, :] = 0.7
    prob, _ = conventional_map(sonar, ALL, laser, ALL,
                               ConventionalParams(neighbourhood=5, output="labels"))
    expected = np.zeros((5, 5))
    expected[2:4, :] = 1.0                 # 5 x 5 confirms the whole sonar wall
    np.testing.assert_array_equal(prob, expected)


def test_unknown_cells_and_the_common_threshold() -> None:
    sonar = np.array([[0.65, 0.35, 0.5, 0.9]])
    laser = np.array([[0.61, 0.6, 0.39, 0.95]])
    sonar_known = np.array([[True, True, True, False]])
    laser_known = np.array([[True, True, False, False]])
    prob, known = conventional_map(sonar, sonar_known, laser, laser_known,
                                   ConventionalParams(t_occ=0.6, t_free=0.4, neighbourhood=1))
    # 0: both occupied -> mean (0.65 + 0.61)/2; 1: laser at exactly t_occ is undecided, sonar
    # free -> 0.35; 2: laser unknown, sonar undecided -> 0.5; 3: nothing known.
    np.testing.assert_allclose(prob, [[0.63, 0.35, 0.5, 0.5]], atol=1e-12)
    assert known.tolist() == [[True, True, True, False]]


def test_bad_parameters_and_shapes() -> None:
    with pytest.raises(ConfigError, match="t_free"):
        ConventionalParams(t_occ=0.3, t_free=0.4)
    with pytest.raises(ConfigError, match="odd"):
        ConventionalParams(neighbourhood=2)
    with pytest.raises(ConfigError, match="output"):
        ConventionalParams(output="mean")
    with pytest.raises(DflogError, match="shapes"):
        conventional_map(np.zeros((2, 2)), np.ones((2, 2), bool), np.zeros((2, 3)),
                         np.ones((2, 3), bool), ConventionalParams())


def test_common_threshold_uses_one_pair_for_every_sensor_then_the_df_fusion() -> None:
    from analysis.conventional import common_threshold_lgm
    from analysis.rebuild.config import BuildConfig, check_config
    from analysis.rebuild.run import derive_layers

    prob = np.array([0.65, 0.6, 0.55, 0.4, 0.39, 0.9])
    known = np.array([True, True, True, True, True, False])
    # > 0.6 -> 1, < 0.4 -> 0, at the thresholds and between them unchanged, unknown untouched.
    np.testing.assert_array_equal(common_threshold_lgm(prob, known),
                                  [1.0, 0.6, 0.55, 0.4, 0.0, 0.9])
    np.testing.assert_array_equal(
        common_threshold_lgm(prob, known, ConventionalParams(output="labels")),
        [1.0, 0.5, 0.5, 0.5, 0.0, 0.9])
    # Sonar [0.7, 0.7, 0.3], laser [0.2, 0.9, 0.5]: thresholded to [1, 1, 0] and [0, 1, 0.5],
    # then the DF's bayes-trust fusion: 4/53 (sonar 0.8 against laser 0.02), 196/197, and
    # sonar 0 -> 0.2 with a laser 0.5: 0.2.
    sonar = (np.array([[0.7, 0.7, 0.3]]), np.ones((1, 3), bool))
    laser = (np.array([[0.2, 0.9, 0.5]]), np.ones((1, 3), bool))
    config = BuildConfig(fusion="bayes-trust", conventional_baseline="common-threshold")
    layers = derive_layers(sonar, laser, config, check_config(config),
                           ("conventional", "common_threshold", "laser_confirmed"))
    np.testing.assert_allclose(layers["conventional"][0], [[4 / 53, 196 / 197, 0.2]],
                               atol=1e-12)
    np.testing.assert_array_equal(layers["common_threshold"][0], layers["conventional"][0])
    # laser-confirmed (k = 3): sonar 0.7 at cell 0 is confirmed by the laser's occupied cell 1
    # next to it -> 0.7; both occupied -> mean 0.8; laser undecided, sonar free -> 0.3.
    np.testing.assert_allclose(layers["laser_confirmed"][0], [[0.7, 0.8, 0.3]], atol=1e-12)
