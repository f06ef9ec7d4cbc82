"""Murphy's cone model (eq. 2-5) as the LGM kernel applies it: worked numbers, hand-computed
cells, regions and guards.

Each case places one cell centre at range r and bearing alpha from a sonar and applies one
reading to the cell's prior 0.5: eq. 8 from 0.5 returns the likelihood P(s|Occupied) itself.
"""

from __future__ import annotations

import math

import pytest

from analysis.lgm import LogOddsGrid
from analysis.sensor_model import ConeModel, LaserModel
from dflog.errors import DflogError
from dflog.world.blueprint import GridFrame

MURPHY = ConeModel(beta=math.radians(15), max_range=10.0, tolerance=0.5)
MODEL = ConeModel(beta=math.radians(20), max_range=5.0, tolerance=0.25)


def likelihood(model: ConeModel, r: float, alpha_deg: float, s: float) -> float | None:
    """P(s|Occupied) of a cell centred at (r, alpha) from the sensor, None if untouched."""
    grid = LogOddsGrid(GridFrame(0.0, 0.0, 1.0, 1, 1))  # one cell, centred at (0.5, 0.5)
    alpha = math.radians(alpha_deg)
    grid.update_cone(0.5 - r * math.cos(alpha), 0.5 - r * math.sin(alpha), 0.0, s, model)
    return float(grid.probability()[0, 0]) if grid.known()[0, 0] else None


def test_murphy_region_two_worked_example() -> None:
    # Murphy 11.1: s = 6, cell at r = 3.5 on the axis: P(s|Empty) = 0.825.
    assert 1.0 - likelihood(MURPHY, 3.5, 0.0, 6.0) == pytest.approx(0.825, abs=1e-12)


def test_murphy_region_one_worked_example() -> None:
    # Murphy 11.1: s = 6, cell at r = 6, alpha = 5 deg: ((10-6)/10 + (15-5)/15)/2 * 0.98.
    p_occ = likelihood(MURPHY, 6.0, 5.0, 6.0)
    assert p_occ == pytest.approx(0.52267, abs=1e-5)
    assert round(p_occ, 4) == 0.5227


@pytest.mark.parametrize(("r", "alpha_deg", "expected"), [
    (1.0, 10.0, 0.35),                # Region II: P(E) = (0.8 + 0.5) / 2 = 0.65
    (2.1, -4.0, 0.6762),              # Region I: ((5 - 2.1)/5 + 16/20) / 2 * 0.98 = 0.69 * 0.98
    (1.75, 0.0, 0.8085),              # r = s - tolerance, Region I (closed): (0.65 + 1)/2 * .98
    (2.25, 0.0, 0.7595),              # r = s + tolerance, Region I: (0.55 + 1)/2 * .98
    (2.3, 0.0, None),                 # beyond s + tolerance: untouched
    (1.0, 20.0 - 1e-9, 0.6),          # at the cone's edge: P(E) = (0.8 + 0) / 2 = 0.4
    (1.0, -21.0, None),               # outside the cone: untouched
])
def test_hand_computed_cells(r: float, alpha_deg: float, expected: float | None) -> None:
    p_occ = likelihood(MODEL, r, alpha_deg, 2.0)
    assert p_occ == (None if expected is None else pytest.approx(expected, abs=1e-9))


@pytest.mark.parametrize("reading", [5.0, 7.0, math.inf])
def test_no_echo_clears_up_to_max_range_and_marks_nothing_occupied(reading: float) -> None:
    # Region II everywhere: P(E) = ((5 - 4.75)/5 + 1)/2 = 0.525, 0.5 at r = R, 0.8 at r = 2.
    assert likelihood(MODEL, 4.75, 0.0, reading) == pytest.approx(0.475, abs=1e-12)
    assert likelihood(MODEL, 5.0, 0.0, reading) == pytest.approx(0.5, abs=1e-12)
    assert likelihood(MODEL, 2.0, 0.0, reading) == pytest.approx(0.2, abs=1e-12)
    assert likelihood(MODEL, 5.05, 0.0, reading) is None


def test_epsilon_guards_the_certain_edges() -> None:
    # Region II at the sensor on the axis: P(E) = 1 -> P(O) = 0 -> epsilon.
    assert likelihood(MODEL, 0.0, 0.0, 3.0) == pytest.approx(1e-3, abs=1e-12)
    # Region I at r = R on the cone's edge: P(O) -> 0 -> epsilon.
    assert likelihood(MODEL, 5.0, 20.0 - 1e-9, 4.9) == pytest.approx(1e-3, abs=1e-12)
    # max_occupied = 1 on the axis at r = 0 would be certain: 1 - epsilon.
    certain = ConeModel(beta=math.radians(20), max_range=5.0, tolerance=0.25, max_occupied=1.0)
    assert likelihood(certain, 0.0, 0.0, 0.1) == pytest.approx(1.0 - 1e-3, abs=1e-12)


@pytest.mark.parametrize("reading", [math.nan, -math.inf, -0.5])
def test_invalid_reading_touches_nothing(reading: float) -> None:
    assert likelihood(MURPHY, 1.0, 0.0, reading) is None
    assert likelihood(MURPHY, 3.0, 0.0, reading) is None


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
