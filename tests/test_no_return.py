"""No-echo policies, Region II variants and the laser's optic-axis footprint on hand-made single
readings (docs/real-data.md): a no echo never adds occupied evidence, ``ignore`` touches
nothing, ``clear:D`` stops at D."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.lgm import LogOddsGrid
from analysis.rebuild.config import BuildConfig, check_config
from analysis.sensor_model import ConeModel, LaserModel, parse_no_return, region_one
from dflog.errors import ConfigError
from dflog.world.blueprint import GridFrame

# 0.1 m cells, sensor at the centre of cell (0, 10) looking along +x: row 10 is the axis.
FRAME = GridFrame(0.0, 0.0, 0.1, 80, 21)
SENSOR = (0.05, 1.05, 0.0)
BETA = math.radians(15)
R = 5.98  # reaches off the cell centres (0.1 k from the sensor): no ties at the edge
NO_ECHO_REACHES = (("ignore", 0.0), ("clear:2.45", 2.45), ("clear:R", math.inf))


def cone(reach: float, region_two: str = "murphy") -> ConeModel:
    return ConeModel(BETA, R, 0.1, no_echo_reach=reach, region_two=region_two)


def beam(reach: float, neighbours: bool = False) -> LaserModel:
    return LaserModel(math.radians(0.5), R, 0.05, no_return_reach=reach,
                      no_return_neighbours=neighbours, axis_halfwidth=0.05)


@pytest.mark.parametrize(("policy", "reach"), NO_ECHO_REACHES)
@pytest.mark.parametrize("region_two", ["murphy", "floor"])
def test_a_sonar_no_echo_never_adds_occupied_evidence(policy: str, reach: float,
                                                      region_two: str) -> None:
    assert parse_no_return(policy, "sonar_no_echo", laser=False).reach == reach
    grid = LogOddsGrid(FRAME)
    grid.update_cone(*SENSOR, math.inf, cone(reach, region_two))
    assert (grid.logodds <= 0.0).all()
    if reach == 0.0:  # ignore touches nothing
        assert not grid.known().any()
        return
    # Murphy's Region II near R, where (R - r)/R + (beta - |alpha|)/beta < 1, would be occupied
    # evidence; floored it is exactly 0.5 (the cells are known, their odds unchanged).
    touched = np.flatnonzero(grid.known()[10])
    assert touched.max() == math.floor(min(reach, R) / 0.1)  # the last centre within reach
    if reach == math.inf:
        # on the axis at r = 5.9 Murphy is still free: P(E) = ((5.98 - 5.9)/5.98 + 1)/2; 0.4 m
        # off it at r = 5.8 (alpha 3.9 deg) it would be P(E) = 0.38: floored to 0.5
        assert grid.probability()[10, 59] == pytest.approx(1 - (0.08 / R + 1) / 2, abs=1e-12)
        assert grid.probability()[6, 58] == 0.5 and grid.known()[6, 58]
    assert grid.probability()[10, 20] == pytest.approx(1 - ((R - 2.0) / R + 1) / 2, abs=1e-12)


def test_clear_stops_at_its_distance_for_sonar_and_laser() -> None:
    sonar, laser = LogOddsGrid(FRAME), LogOddsGrid(FRAME)
    sonar.update_cone(*SENSOR, math.inf, cone(2.45))
    laser.update_scan(*SENSOR, np.array([0.0]), np.array([math.inf]), beam(2.45))
    for grid in (sonar, laser):
        row = grid.known()[10]  # the centre of cell k is 0.1 k from the sensor
        assert row[:25].all() and not row[25:].any()  # r = 2.4 is the last, 2.5 is past D
        assert (grid.logodds <= 0.0).all()


def test_laser_ignore_touches_nothing_and_neighbours_guard_the_clearing() -> None:
    angles = np.radians([-1.0, 0.0, 1.0])
    grid = LogOddsGrid(FRAME)
    grid.update_scan(*SENSOR, angles, np.full(3, math.inf), beam(0.0))
    assert not grid.known().any()
    # clear-if-neighbours: the middle no-return beam between two echoes clears nothing; the
    # echoes map as usual (their own Region I and II).
    guarded = LogOddsGrid(FRAME)
    guarded.update_scan(*SENSOR, angles, np.array([3.0, math.inf, 3.0]), beam(5.0, True))
    plain = LogOddsGrid(FRAME)
    plain.update_scan(*SENSOR, angles, np.array([3.0, math.inf, 3.0]), beam(5.0, False))
    echoes_only = LogOddsGrid(FRAME)
    echoes_only.update_scan(*SENSOR, angles, np.array([3.0, math.nan, 3.0]), beam(5.0))
    np.testing.assert_array_equal(guarded.logodds, echoes_only.logodds)
    # without the guard the no-return beam clears its axis to 5 m (row 10, beyond the echoes)
    assert plain.known()[10, 40:50].all() and not guarded.known()[10, 40:].any()
    # all three without a return: the middle one clears (its neighbours too)
    alone = LogOddsGrid(FRAME)
    alone.update_scan(*SENSOR, angles, np.full(3, math.inf), beam(5.0, True))
    assert alone.known()[10, :50].all() and not alone.known()[10, 51:].any()
    assert (alone.logodds <= 0).all()


def test_floor_keeps_region_two_free_and_murphy_marks_the_cone_edge() -> None:
    murphy, floor = LogOddsGrid(FRAME), LogOddsGrid(FRAME)
    murphy.update_cone(*SENSOR, 5.0, cone(0.0, "murphy"))
    floor.update_cone(*SENSOR, 5.0, cone(0.0, "floor"))
    region_two = murphy.known() & (np.arange(FRAME.width)[None, :] < 45)  # r < s - tol
    assert (murphy.logodds[region_two] > 0).any()  # occupied evidence from a passing reading
    assert (floor.logodds[region_two] <= 0).all()
    # Region I is the same under both
    assert murphy.logodds[10, 50] == floor.logodds[10, 50] > 0


def test_policy_and_config_errors_name_the_key() -> None:
    for text in ("clear", "clear:-1", "clear:x", "wipe:2", "clear-if-neighbours:3"):
        with pytest.raises(ConfigError, match="sonar_no_echo"):
            parse_no_return(text, "sonar_no_echo", laser=False)
    assert parse_no_return("clear-if-neighbours:3", "laser_no_return", laser=True) == \
        parse_no_return("clear-if-neighbours:3", "k", laser=True)
    for key, value in (("sonar_region_two", "literal"), ("laser_footprint", "disc"),
                       ("readings_per_pose", 0), ("sonar_beam_half_angle", 2.0),
                       ("laser_no_return", "clear:0")):
        with pytest.raises(ConfigError, match=key):
            check_config(BuildConfig(**{key: value}))


def test_region_one_is_half_a_cell_diagonal_at_least() -> None:
    assert region_one(None, 0.03, 0.05) == pytest.approx(0.05 * math.sqrt(0.5))
    assert region_one(None, 0.03, 0.02) == 0.03
    assert region_one(None, 0.1, 0.2) == pytest.approx(0.2 * math.sqrt(0.5))
    assert region_one(0.01, 0.1, 0.2) == 0.01  # an explicit tolerance stands


def test_the_paper_v1_recipe_file_is_the_named_recipe() -> None:
    from pathlib import Path

    from analysis.rebuild.config import RECIPES
    from analysis.rebuild.config_file import load_build_config

    path = Path(__file__).resolve().parent.parent / "analysis/rebuild/recipes/paper-v1.toml"
    assert load_build_config(path) == RECIPES["paper-v1"]
