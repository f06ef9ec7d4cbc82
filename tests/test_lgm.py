"""Local grid maps: eq. 8 in log-odds equals the literal per-cell eq. 8, the cell sets are exact."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from analysis import kernels
from analysis.lgm import LogOddsGrid
from analysis.literal import literal_cone_update, literal_scan_update
from analysis.sensor_model import ConeModel, LaserModel
from dflog.errors import DflogError
from dflog.world.blueprint import GridFrame

FRAME = GridFrame(-1.0, -0.5, 0.1, 36, 30)  # 3.6 m x 3.0 m, 10 cm cells
SONAR = ConeModel(beta=math.radians(15), max_range=3.0, tolerance=0.1)


def eq8(prior: float, p_occ: float) -> float:
    """Eq. 8 in probabilities."""
    return p_occ * prior / (p_occ * prior + (1.0 - p_occ) * (1.0 - prior))


def test_single_reading_hand_computed_cells() -> None:
    grid = LogOddsGrid(GridFrame(0.0, 0.0, 0.5, 8, 3))
    model = ConeModel(beta=math.radians(10), max_range=5.0, tolerance=0.25)
    # Sensor at (0.25, 0.75) (the centre of cell (0, 1)) facing +x, reading 2.5 m: cells of row 1
    # lie on the axis at r = 0, 0.5, ..., 3.5.
    grid.update_cone(0.25, 0.75, 0.0, 2.5, model)
    prob = grid.probability()
    # r = 0: P(E) = 1 -> P(O) = epsilon.  r = 1: P(E) = (0.8 + 1)/2 = 0.9.
    assert prob[1, 0] == pytest.approx(1e-3, abs=1e-12)
    assert prob[1, 2] == pytest.approx(0.1, abs=1e-12)
    # r = 2.5 in Region I: (0.5 + 1)/2 * 0.98 = 0.735; r = 3 is beyond s + tolerance.
    assert prob[1, 5] == pytest.approx(0.735, abs=1e-12)
    assert prob[1, 6] == 0.5
    # Rows 0 and 2 are at +-0.5 m: at 2 m that is 14 deg off axis, outside the 10 deg cone...
    assert not grid.known()[0].any() and not grid.known()[2].any()
    assert grid.known()[1].tolist() == [True] * 6 + [False] * 2
    # ... and a second identical reading is eq. 8 applied again: 0.735 -> 0.8850...
    grid.update_cone(0.25, 0.75, 0.0, 2.5, model)
    assert grid.probability()[1, 5] == pytest.approx(eq8(0.735, 0.735), abs=1e-12)
    assert grid.updates[1].tolist() == [2] * 6 + [0] * 2


def test_region_one_edges_are_closed_in_both_kernels() -> None:
    # Cells on the axis at r = 0, 0.5, ..., 3.5 (exact in binary); s = 2.25, tolerance 0.25:
    # r = 2.0 and r = 2.5 lie exactly on Region I's edges and belong to it.
    frame = GridFrame(0.0, 0.0, 0.5, 8, 3)
    cone = ConeModel(beta=math.radians(10), max_range=5.0, tolerance=0.25)
    beam = LaserModel(math.radians(1), 5.0, 0.25)
    sonar, laser = LogOddsGrid(frame), LogOddsGrid(frame)
    sonar.update_cone(0.25, 0.75, 0.0, 2.25, cone)
    laser.update_scan(0.25, 0.75, 0.0, np.array([0.0]), np.array([2.25]), beam)
    for grid in (sonar, laser):
        prob = grid.probability()[1]
        assert prob[4] == pytest.approx((0.6 + 1) / 2 * 0.98, abs=1e-12)  # r = 2: Region I
        assert prob[5] == pytest.approx((0.5 + 1) / 2 * 0.98, abs=1e-12)  # r = 2.5: Region I
        assert prob[3] == pytest.approx(1 - (0.7 + 1) / 2, abs=1e-12)  # r = 1.5: Region II
        assert grid.known()[1].tolist() == [True] * 6 + [False] * 2


def test_sonar_lgm_equals_literal_eq8_on_random_readings() -> None:
    rng = np.random.default_rng(7)
    grid = LogOddsGrid(FRAME)
    literal = [[0.5] * FRAME.width for _ in range(FRAME.height)]
    touched = np.zeros((FRAME.height, FRAME.width), np.int32)
    for _ in range(40):
        x, y = rng.uniform(-1.2, 2.8), rng.uniform(-0.7, 2.7)  # some poses off the grid
        yaw = rng.uniform(-math.pi, math.pi)
        s = rng.choice([rng.uniform(0.05, 2.5), 3.0, math.inf, math.nan], p=[.85, .05, .05, .05])
        before = np.array(literal)
        grid.update_cone(x, y, yaw, s, SONAR)
        literal_cone_update(literal, FRAME, x, y, yaw, s, SONAR)
        touched += np.array(literal) != before
    expected = np.array(literal)
    assert np.abs(grid.logodds).max() < 30  # far from saturating the literal's probabilities
    assert grid.known().sum() > 300
    np.testing.assert_allclose(grid.probability(), expected, rtol=0, atol=1e-9)
    # The same cells were touched: every touch moves a probability except a no echo's floored
    # Region II (P(s|O) = 0.5), so every moved cell is known and no known cell is left unmoved
    # outside a no echo's cone.
    assert (grid.known() >= (touched > 0)).all()
    assert (grid.known() & (touched == 0)).sum() < (grid.known().sum() // 10)


@pytest.mark.parametrize(("group", "beams", "jitter", "on_axis"), [
    (1, 61, 0.0, True),   # 240 deg, 4 deg apart: the blind wedge behind the sensor is cut out
    (3, 61, 0.0, True),   # grouped: every third beam, 12 deg apart
    (1, 26, 0.0, True),   # 100 deg: the field of view is a convex wedge
    (1, 61, 0.3, True),   # unevenly spaced beams: the nearest beam by search
    (1, 61, 0.0, False),  # the literal cone: each cell scored with its own alpha
    (1, 61, 0.3, False),
])
@pytest.mark.parametrize(("axis", "no_return", "neighbours", "axis_cost"), [
    (math.inf, math.inf, False, 10.0),  # the whole wedge, no returns cleared to R
    (0.05, math.inf, False, 0.0),       # the optic-axis footprint, walking the axes
    (0.05, math.inf, False, math.inf),  # ... over the window
    (0.05, 1.2, True, 0.0),             # ... with clear-if-neighbours:1.2
    (math.inf, 0.0, False, 10.0),       # no returns ignored
])
def test_laser_lgm_equals_literal_nearest_beam_eq8(group: int, beams: int, jitter: float,
                                                    on_axis: bool, axis: float,
                                                    no_return: float, neighbours: bool,
                                                    axis_cost: float) -> None:
    rng = np.random.default_rng(11 + group + beams)
    step = math.radians(4.0)
    angles = (np.arange(beams) - (beams - 1) / 2) * step
    angles += rng.uniform(-jitter, jitter, beams) * step
    model = LaserModel.for_scan(step, 2.5, 0.1, group=group, on_axis=on_axis,
                                axis_halfwidth=axis, no_return_reach=no_return,
                                no_return_neighbours=neighbours)
    grid = LogOddsGrid(FRAME)
    grid.axis_cost = axis_cost
    literal = [[0.5] * FRAME.width for _ in range(FRAME.height)]
    for _ in range(6):
        x, y, yaw = rng.uniform(-0.5, 2.3), rng.uniform(0.0, 2.0), rng.uniform(-math.pi, math.pi)
        ranges = rng.uniform(0.2, 2.4, angles.size)
        ranges[rng.random(angles.size) < 0.1] = math.nan
        ranges[rng.random(angles.size) < 0.1] = math.inf
        ranges[rng.random(angles.size) < 0.05] = 3.0  # beyond max_range: no echo
        grid.update_scan(x, y, yaw, angles, ranges, model)
        literal_scan_update(literal, FRAME, x, y, yaw, angles.tolist(), ranges.tolist(), model)
    assert grid.known().sum() > (200 if math.isinf(axis) else 80)
    np.testing.assert_allclose(grid.probability(), np.array(literal), rtol=0, atol=1e-9)


def test_the_axis_walk_keeps_a_wide_footprint_past_a_beams_end() -> None:
    """A cell within a wide half-width of a slanted beam's axis projects past the beam's end
    along the walked axis: the walk still finds every cell the window finds."""
    model = LaserModel(0.3, 4.0, 0.05, axis_halfwidth=5.5 * FRAME.resolution)
    for heading in np.linspace(-math.pi, math.pi, 41):
        walked, windowed = LogOddsGrid(FRAME), LogOddsGrid(FRAME)
        walked.axis_cost, windowed.axis_cost = 0.0, math.inf
        for grid in (walked, windowed):
            grid.update_scan(0.8, 1.0, float(heading), np.array([0.0]), np.array([1.9]), model)
        # the cone of 0.3 rad out to 1.9 m holds about 0.3 * 19^2 = 108 cells of 10 cm; the
        # grid's edge cuts some headings' cones short, to no fewer than 40
        assert walked.known().sum() > 40
        assert (walked.known() == windowed.known()).all()
        assert (walked.logodds == windowed.logodds).all()


def test_laser_beam_hits_one_cell_and_clears_before_it() -> None:
    # One beam along +x from the centre of cell (0, 2); 0.5 m cells; reading 2 m.
    frame = GridFrame(0.0, 0.0, 0.5, 8, 5)
    grid = LogOddsGrid(frame)
    model = LaserModel(math.radians(1), 3.0, 0.1)
    grid.update_scan(0.25, 1.25, 0.0, np.array([0.0]), np.array([2.0]), model)
    known = grid.known()
    assert known[2].tolist() == [True] * 5 + [False] * 3
    assert known.sum() == 5
    prob = grid.probability()
    # Region I at r = 2: ((3 - 2)/3 + 1)/2 * 0.98 = 0.65333...; Region II at r = 1: P(E) =
    # (2/3 + 1)/2 = 0.8333...
    assert prob[2, 4] == pytest.approx((1 / 3 + 1) / 2 * 0.98, abs=1e-12)
    assert prob[2, 2] == pytest.approx(1 - (2 / 3 + 1) / 2, abs=1e-12)


def test_laser_invalid_beams_update_nothing_and_no_return_clears_to_max_range() -> None:
    frame = GridFrame(0.0, 0.0, 0.5, 8, 5)
    model = LaserModel(math.radians(1), 3.0, 0.1)
    grid = LogOddsGrid(frame)
    grid.update_scan(0.25, 1.25, 0.0, np.array([0.0]), np.array([math.nan]), model)
    grid.update_scan(0.25, 1.25, 0.0, np.array([0.0]), np.array([-math.inf]), model)
    assert not grid.known().any()
    grid.update_scan(0.25, 1.25, 0.0, np.array([0.0]), np.array([math.inf]), model)
    # Cells at r = 0 .. 3 m (cols 0-6) cleared, nothing occupied.
    assert grid.known()[2].tolist() == [True] * 7 + [False]
    assert (grid.probability()[2, :7] <= 0.5).all()


def test_unsorted_angles_are_sorted_with_their_ranges() -> None:
    frame = GridFrame(-2.0, -2.0, 0.1, 40, 40)
    model = LaserModel(math.radians(5), 3.0, 0.1)
    angles = np.radians([-60.0, -30.0, 0.0, 30.0, 60.0])
    ranges = np.array([1.0, 1.5, 2.0, 1.2, math.nan])
    ordered, shuffled = LogOddsGrid(frame), LogOddsGrid(frame)
    ordered.update_scan(0.0, 0.0, 0.3, angles, ranges, model)
    order = [3, 0, 4, 2, 1]
    shuffled.update_scan(0.0, 0.0, 0.3, angles[order], ranges[order], model)
    assert ordered.known().sum() > 50
    assert (ordered.logodds == shuffled.logodds).all()


def test_clamp_bounds_the_logodds() -> None:
    frame = GridFrame(0.0, 0.0, 0.5, 8, 3)
    model = ConeModel(beta=math.radians(10), max_range=5.0, tolerance=0.25)
    grid = LogOddsGrid(frame, clamp=(0.1192, 0.971))
    for _ in range(20):
        grid.update_cone(0.25, 0.75, 0.0, 2.5, model)
    prob = grid.probability()
    assert prob[1, 5] == pytest.approx(0.971, abs=1e-12)
    assert prob[1, 2] == pytest.approx(0.1192, abs=1e-12)
    unclamped = LogOddsGrid(frame)
    for _ in range(20):
        unclamped.update_cone(0.25, 0.75, 0.0, 2.5, model)
    assert unclamped.probability()[1, 5] > 0.999


def test_probability_is_half_where_never_updated_and_updates_count_touches() -> None:
    grid = LogOddsGrid(FRAME)
    grid.update_cone(0.5, 1.0, 0.0, 1.0, SONAR)
    grid.update_cone(0.5, 1.0, 0.0, 1.0, SONAR)
    assert grid.updates.max() == 2 and set(np.unique(grid.updates)) == {0, 2}
    assert (grid.probability()[~grid.known()] == 0.5).all()
    assert (grid.probability()[grid.known()] != 0.5).all()


def test_bad_grid_and_scan_inputs_are_refused() -> None:
    with pytest.raises(DflogError, match="clamp"):
        LogOddsGrid(FRAME, clamp=(0.6, 0.9))
    with pytest.raises(DflogError, match="width"):
        LogOddsGrid(GridFrame(0.0, 0.0, 0.1, 0, 4))
    grid = LogOddsGrid(FRAME)
    model = LaserModel(0.01, 3.0, 0.1)
    with pytest.raises(DflogError, match="same length"):
        grid.update_scan(0, 0, 0, np.zeros(3), np.zeros(4), model)
    with pytest.raises(DflogError, match="repeated"):
        grid.update_scan(0, 0, 0, np.zeros(3), np.ones(3), model)
    with pytest.raises(DflogError, match="NaN"):
        grid.update_scan(0, 0, 0, np.array([0.0, math.nan]), np.ones(2), model)
    with pytest.raises(DflogError, match=r"within \[-pi, pi\]"):
        grid.update_scan(0, 0, 0, np.array([0.0, 3.5]), np.ones(2), model)
    for pose in ((math.nan, 0, 0), (0, -math.inf, 0), (0, 0, math.inf)):  # the kernel's check
        with pytest.raises(DflogError, match="finite"):
            grid.update_cone(*pose, 1.0, SONAR)
    with pytest.raises(DflogError, match="finite"):
        grid.update_scan(0, 0, math.inf, np.zeros(1), np.ones(1), model)
    assert not grid.known().any()


@njit  # not cached: a cache would not see changes to the kernel it inlines
def _kernel_atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    out = np.empty(y.size)
    for i in range(y.size):
        out[i] = kernels._atan2_abs(y[i], x[i])
    return out


def test_kernel_arctangent_matches_numpy() -> None:
    rng = np.random.default_rng(3)
    y = np.abs(rng.standard_normal(20000)) * 10.0 ** rng.uniform(-6, 3, 20000)
    x = rng.standard_normal(20000) * 10.0 ** rng.uniform(-6, 3, 20000)
    # Edges of the reduction: ratios at 0.66 and 1, zeros, the axes.
    y = np.concatenate([y, [0.66, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.66]])
    x = np.concatenate([x, [1.0, 1.0, 1.0, -1.0, 0.0, 0.0, -1.0, -1.0]])
    error = np.abs(_kernel_atan2(y, x) - np.arctan2(y, x))
    assert error.max() <= 1e-15


def test_kernel_logarithm_matches_numpy() -> None:
    rng = np.random.default_rng(4)
    values = np.concatenate([10.0 ** rng.uniform(-8, 8, 20000),
                             [1.0, 2.0, 0.5, math.sqrt(2.0), 1e-3 / 0.999, 0.999 / 1e-3]])
    logs = values.copy()
    kernels.log_in_place(logs, np.empty(values.size))
    expected = np.log(values)
    assert np.all(np.abs(logs - expected) <= 1e-15 * np.maximum(1.0, np.abs(expected)))
    assert logs[-6] == 0.0  # odds 1 (an untouched cell) adds exactly nothing


def test_a_loaded_kernel_is_called_without_its_loading_guard() -> None:
    grid = LogOddsGrid(FRAME)  # the JIT's kernel, whichever kind the grids call
    kernels.cone_update(grid.logodds, grid.updates, grid._cone_grid, 0.5, 0.5, 0.0, 1.0,
                        SONAR.kernel_parameters)
    assert not isinstance(kernels.cone_update, kernels._SignalsDeferredOnLoad)
    assert kernels.cone_update.__name__ == "cone_update" and hasattr(kernels.cone_update,
                                                                     "signatures")
