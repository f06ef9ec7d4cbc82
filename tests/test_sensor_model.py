"""Murphy's cone model (eq. 2-5): worked numbers, hand-computed cells, regions and guards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.sensor_model import ConeModel, LaserModel, cone_likelihood
from dflog.errors import DflogError

MURPHY = ConeModel(beta=math.radians(15), max_range=10.0, tolerance=0.5)


def test_murphy_region_two_worked_example() -> None:
    # Murphy 11.1: s = 6, cell at r = 3.5 on the axis: P(s|Empty) = 0.825.
    p_occ, touched = cone_likelihood(MURPHY, np.array([3.5]), np.array([0.0]), 6.0)
    assert touched[0]
    assert 1.0 - p_occ[0] == pytest.approx(0.825, abs=1e-12)


def test_murphy_region_one_worked_example() -> None:
    # Murphy 11.1: s = 6, cell at r = 6, alpha = 5 deg: ((10-6)/10 + (15-5)/15)/2 * 0.98.
    p_occ, touched = cone_likelihood(MURPHY, np.array([6.0]), np.array([math.radians(5)]), 6.0)
    assert touched[0]
    assert p_occ[0] == pytest.approx(0.52267, abs=1e-5)
    assert round(p_occ[0], 4) == 0.5227


def test_hand_computed_cells() -> None:
    model = ConeModel(beta=math.radians(20), max_range=5.0, tolerance=0.25)
    r = np.array([1.0, 2.1, 1.75, 2.25, 2.3, 1.0, 1.0])
    alpha = np.radians([10.0, -4.0, 0.0, 0.0, 0.0, 20.0, -21.0])
    p_occ, touched = cone_likelihood(model, r, alpha, 2.0)
    # Region II: P(E) = (0.8 + 0.5) / 2 = 0.65.
    assert p_occ[0] == pytest.approx(0.35, abs=1e-12)
    # Region I: ((5 - 2.1)/5 + 16/20) / 2 * 0.98 = 0.69 * 0.98.
    assert p_occ[1] == pytest.approx(0.6762, abs=1e-12)
    # r = s - tolerance and r = s + tolerance are in Region I (closed): (0.65 + 1)/2 * .98 and
    # (0.55 + 1)/2 * .98.
    assert p_occ[2] == pytest.approx(0.8085, abs=1e-12)
    assert p_occ[3] == pytest.approx(0.7595, abs=1e-12)
    # Beyond s + tolerance: untouched.
    assert not touched[4] and p_occ[4] == 0.5
    # |alpha| = beta is inside (closed cone): P(E) = (0.8 + 0) / 2 = 0.4.
    assert touched[5] and p_occ[5] == pytest.approx(0.6, abs=1e-12)
    # Outside the cone: untouched.
    assert not touched[6] and p_occ[6] == 0.5
    assert touched.tolist() == [True, True, True, True, False, True, False]


def test_no_echo_clears_up_to_max_range_and_marks_nothing_occupied() -> None:
    model = ConeModel(beta=math.radians(20), max_range=5.0, tolerance=0.25)
    r = np.array([4.75, 5.0, 5.05, 2.0])
    alpha = np.zeros(4)
    for reading in (5.0, 7.0, math.inf):
        p_occ, touched = cone_likelihood(model, r, alpha, reading)
        assert touched.tolist() == [True, True, False, True]
        # Region II everywhere: P(E) = ((5 - 4.75)/5 + 1)/2 = 0.525, 0.5 at r = R, 0.8 at r = 2.
        assert p_occ[0] == pytest.approx(0.475, abs=1e-12)
        assert p_occ[1] == pytest.approx(0.5, abs=1e-12)
        assert p_occ[3] == pytest.approx(0.2, abs=1e-12)
        assert (p_occ <= 0.5).all()


def test_epsilon_guards_the_certain_edges() -> None:
    model = ConeModel(beta=math.radians(20), max_range=5.0, tolerance=0.25, epsilon=1e-3)
    # Region II at the sensor on the axis: P(E) = 1 -> P(O) = 0 -> epsilon.
    p_occ, _ = cone_likelihood(model, np.array([0.0]), np.array([0.0]), 3.0)
    assert p_occ[0] == pytest.approx(1e-3, abs=1e-15)
    # Region I at r = R on the cone's edge: P(O) = 0 -> epsilon.
    p_occ, touched = cone_likelihood(model, np.array([5.0]), np.array([math.radians(20)]), 4.9)
    assert touched[0] and p_occ[0] == pytest.approx(1e-3, abs=1e-15)
    # max_occupied = 1 on the axis at r = 0 would be certain: 1 - epsilon.
    certain = ConeModel(beta=math.radians(20), max_range=5.0, tolerance=0.25, max_occupied=1.0)
    p_occ, _ = cone_likelihood(certain, np.array([0.0]), np.array([0.0]), 0.1)
    assert p_occ[0] == pytest.approx(1.0 - 1e-3, abs=1e-15)


@pytest.mark.parametrize("reading", [math.nan, -math.inf, -0.5])
def test_invalid_reading_touches_nothing(reading: float) -> None:
    p_occ, touched = cone_likelihood(MURPHY, np.array([1.0, 3.0]), np.zeros(2), reading)
    assert not touched.any()
    assert p_occ.tolist() == [0.5, 0.5]


def test_broadcasts_a_grid_of_ranges_and_angles() -> None:
    r = np.linspace(0.0, 12.0, 7)[:, None]
    alpha = np.radians(np.linspace(-20.0, 20.0, 5))[None, :]
    p_occ, touched = cone_likelihood(MURPHY, r, alpha, 6.0)
    assert p_occ.shape == touched.shape == (7, 5)
    # alpha = +-20 deg is outside the 15 deg cone; r = 8, 10, 12 are beyond s + tolerance.
    assert not touched[:, [0, 4]].any()
    assert not touched[4:].any()
    assert touched[:4, 1:4].all()


def test_laser_model_for_scan_tiles_the_beams() -> None:
    model = LaserModel.for_scan(math.radians(0.36), 5.6, 0.05, group=3)
    assert model.beam_half_angle == pytest.approx(math.radians(0.54))
    assert (model.max_range, model.tolerance, model.group, model.max_occupied) == (5.6, 0.05, 3,
                                                                                 0.98)


@pytest.mark.parametrize("kwargs", [
    {"beta": 0.0}, {"beta": 2.0}, {"max_range": 0.0}, {"tolerance": -0.1},
    {"max_occupied": 1.5}, {"epsilon": 0.0},
])
def test_bad_parameters_are_refused(kwargs: dict) -> None:
    values = {"beta": 0.3, "max_range": 5.0, "tolerance": 0.1} | kwargs
    with pytest.raises(DflogError, match="expected"):
        ConeModel(**values)


def test_bad_laser_group_is_refused() -> None:
    with pytest.raises(DflogError, match="group"):
        LaserModel(0.01, 5.6, 0.05, group=0)
