"""Blueprint metrics and blueprint alignment on small hand-made grids, values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.align import blueprint_on, map_block, resample_nearest
from analysis.metrics import (
    METRIC_NAMES,
    blueprint_metrics,
    brier_score,
    chamfer_distances,
    cross_entropy_bits,
    double_boundary_share,
    occupancy_confusion,
    occupied_thickness_ratio,
    roc_auc,
    unknown_fraction,
)
from dflog.errors import DflogError
from dflog.world.blueprint import GridFrame, MapGrid, blueprint_from_grid

OCC, FREE, UNK = 100, 0, -1  # blueprint raster values


def test_brier_and_cross_entropy_over_known_blueprint_cells() -> None:
    prob = np.array([[0.9, 0.2], [0.5, 0.7]])
    truth = np.array([[OCC, FREE], [OCC, UNK]], np.int8)
    # (0.9-1)^2 + (0.2-0)^2 + (0.5-1)^2 = 0.01 + 0.04 + 0.25, over 3 cells; 0.7 is not scored.
    assert brier_score(prob, truth) == pytest.approx(0.1)
    expected = (-math.log2(0.9) - math.log2(0.8) + 1.0) / 3
    assert cross_entropy_bits(prob, truth) == pytest.approx(expected)


def test_cross_entropy_clamps_a_certain_wrong_cell() -> None:
    prob = np.array([[1.0]])
    truth = np.array([[FREE]], np.int8)
    assert cross_entropy_bits(prob, truth) == pytest.approx(-math.log2(0.001))


def test_roc_auc_separated_and_with_ties() -> None:
    truth = np.array([[OCC, OCC, FREE]], np.int8)
    assert roc_auc(np.array([[0.9, 0.5, 0.2]]), truth) == 1.0
    # Pairs (occupied, free): (.5,.5) tie = 1/2, (.5,.3), (.8,.5), (.8,.3) = 1 each -> 3.5 / 4.
    truth = np.array([[OCC, OCC, FREE, FREE]], np.int8)
    assert roc_auc(np.array([[0.5, 0.8, 0.5, 0.3]]), truth) == pytest.approx(0.875)
    assert math.isnan(roc_auc(np.array([[0.5, 0.8]]), np.array([[OCC, OCC]], np.int8)))


def test_confusion_counts_only_inside_the_blueprint() -> None:
    prob = np.array([[0.9, 0.4, 0.6, 0.1, 0.9, 0.5]])
    truth = np.array([[OCC, OCC, FREE, FREE, UNK, OCC]], np.int8)
    # tp: cell 0; fp: cell 2; fn: cells 1 and 5 (0.5 is not occupied); cell 4 is outside.
    scores = occupancy_confusion(prob, truth)
    assert scores == pytest.approx({"precision": 0.5, "recall": 1 / 3, "f1": 0.4, "iou": 0.25})


def _wall_world(shape: tuple[int, int] = (5, 7)) -> np.ndarray:
    """All known, free, with a true wall down column 0."""
    truth = np.full(shape, FREE, np.int8)
    truth[:, 0] = OCC
    return truth


def test_chamfer_and_hausdorff_in_metres() -> None:
    truth = _wall_world()
    prob = np.full(truth.shape, 0.2)
    prob[0:3, 0] = 0.9   # the wall's upper three cells found
    prob[2, 3] = 0.9     # one spurious cell three cells away
    d = chamfer_distances(prob, truth, resolution=0.1)
    # map->blueprint: [0, 0, 0, 0.3]; p95 interpolates at 0.95*3 = 2.85 -> 0.255
    assert d["chamfer_map_to_blueprint_mean_m"] == pytest.approx(0.075)
    assert d["chamfer_map_to_blueprint_p95_m"] == pytest.approx(0.255)
    # blueprint->map: rows 0-2 found, row 3 one cell from row 2, row 4 two cells: [0,0,0,.1,.2]
    assert d["chamfer_blueprint_to_map_mean_m"] == pytest.approx(0.06)
    assert d["chamfer_blueprint_to_map_p95_m"] == pytest.approx(0.18)
    assert d["chamfer_m"] == pytest.approx((0.075 + 0.06) / 2)
    assert d["hausdorff_p95_m"] == pytest.approx(0.255)


def test_chamfer_is_nan_without_occupied_map_cells() -> None:
    truth = _wall_world()
    d = chamfer_distances(np.full(truth.shape, 0.2), truth, resolution=0.1)
    assert all(math.isnan(value) for value in d.values())


def test_occupied_thickness_ratio_of_a_doubled_wall() -> None:
    truth = _wall_world()
    prob = np.full(truth.shape, 0.2)
    prob[:, 0:2] = 0.9   # the wall two cells thick: 10 map cells for 5 true cells
    prob[2, 5] = 0.9     # 5 cells from the wall: beyond the 3-cell neighbourhood
    assert occupied_thickness_ratio(prob, truth, near_wall_cells=3) == pytest.approx(2.0)
    assert occupied_thickness_ratio(prob, truth, near_wall_cells=5) == pytest.approx(2.2)


def test_double_boundary_counts_offset_copies_separated_by_free_cells() -> None:
    truth = _wall_world()
    prob = np.full(truth.shape, 0.5)
    prob[:, 0] = 0.9          # the wall itself (distance 0)
    prob[0:3, 1:3] = 0.2      # free gap in rows 0-2
    prob[3:5, 1:3] = 0.9      # a thick wall in rows 3-4 (distances 1 and 2, connected)
    prob[:, 3] = 0.9          # a copy three cells off the wall
    # Candidates (distance 2..6): column 3 (5 cells) and column 2 rows 3-4. Only column 3 rows 0-2
    # have a free cell between them and the wall. Map-occupied cells: 5 + 4 + 5 = 14.
    assert double_boundary_share(prob, truth) == pytest.approx(3 / 14)
    # With the copy beyond the search distance nothing counts.
    assert double_boundary_share(prob, truth, max_cells=2.5) == 0.0


def test_double_boundary_ignores_a_copy_behind_unknown_cells() -> None:
    truth = _wall_world((1, 5))
    prob = np.array([[0.9, 0.5, 0.5, 0.9, 0.5]])
    assert double_boundary_share(prob, truth) == 0.0
    prob[0, 2] = 0.1
    assert double_boundary_share(prob, truth) == pytest.approx(0.5)


def test_unknown_fraction_of_the_blueprint() -> None:
    known = np.array([[True, False], [True, False]])
    truth = np.array([[OCC, FREE], [FREE, UNK]], np.int8)
    assert unknown_fraction(known, truth) == pytest.approx(1 / 3)


def test_blueprint_metrics_names_every_metric_and_match_is_one_minus_cross_entropy() -> None:
    rng = np.random.default_rng(7)
    truth = _wall_world((12, 10))
    truth[0, :] = UNK
    prob = rng.uniform(0.0, 1.0, truth.shape)
    known = prob != 0.5
    values = blueprint_metrics(prob, known, truth, resolution=0.05)
    assert list(values) == list(METRIC_NAMES)
    assert values["match_bits"] == pytest.approx(1.0 - values["cross_entropy_bits"])


def test_blueprint_metrics_refuse_a_blueprint_on_another_frame() -> None:
    truth = _wall_world()
    with pytest.raises(DflogError, match=r"grid \(5, 6\), known mask \(5, 7\) and blueprint "
                                         r"\(5, 7\): expected one shape"):
        blueprint_metrics(np.full((5, 6), 0.5), np.ones(truth.shape, bool), truth, 0.05)


def test_a_perfect_map_scores_perfectly() -> None:
    truth = _wall_world()
    prob = np.where(truth == OCC, 1.0, 0.0)
    values = blueprint_metrics(prob, np.ones(truth.shape, bool), truth, resolution=0.05)
    assert values["roc_auc"] == 1.0
    assert values["f1"] == 1.0 and values["iou"] == 1.0
    assert values["hausdorff_p95_m"] == 0.0
    assert values["occupied_thickness_ratio"] == 1.0
    assert values["double_boundary_share"] == 0.0
    assert values["unknown_fraction"] == 0.0
    assert values["brier"] == 0.0
    assert values["match_bits"] == pytest.approx(1.0 + math.log2(0.999))


# --- alignment --------------------------------------------------------------------------------

def test_resample_identical_frames_is_a_copy() -> None:
    data = np.arange(12, dtype=np.int8).reshape(3, 4)
    frame = GridFrame(1.0, 2.0, 0.1, 4, 3)
    assert np.array_equal(resample_nearest(data, frame, frame), data)


def test_resample_coarse_blueprint_onto_finer_shifted_grid() -> None:
    blueprint = np.array([[0, 100], [100, -1]], np.int8)   # 0.1 m cells from (0, 0)
    source = GridFrame(0.0, 0.0, 0.1, 2, 2)
    target = GridFrame(-0.05, 0.0, 0.05, 5, 4)              # one 0.05 cell further left
    expected = np.array([[-1, 0, 0, 100, 100],
                         [-1, 0, 0, 100, 100],
                         [-1, 100, 100, -1, -1],
                         [-1, 100, 100, -1, -1]], np.int8)
    assert np.array_equal(resample_nearest(blueprint, source, target), expected)


def test_resample_refuses_disjoint_frames_and_absurd_ratios() -> None:
    data = np.zeros((2, 2), np.int8)
    source = GridFrame(0.0, 0.0, 0.1, 2, 2)
    with pytest.raises(DflogError, match="do not overlap"):
        resample_nearest(data, source, GridFrame(5.0, 0.0, 0.1, 2, 2))
    with pytest.raises(DflogError, match="differ by a factor 10"):
        resample_nearest(data, source, GridFrame(0.0, 0.0, 0.01, 20, 20))


def test_map_block_keeps_the_world_rectangle() -> None:
    blueprint = GridFrame(0.0, 0.0, 0.1, 10, 10)
    assert map_block("P1", 2, 3, 4, 5, blueprint, blueprint) == (2, 3, 4, 5)
    finer = GridFrame(0.0, 0.0, 0.05, 20, 20)
    assert map_block("P1", 2, 3, 4, 5, blueprint, finer) == (4, 6, 8, 10)
    shifted = GridFrame(0.2, -0.1, 0.1, 10, 10)
    assert map_block("P1", 2, 3, 4, 5, blueprint, shifted) == (3, 1, 4, 5)


def test_map_block_outside_the_grid_names_the_block() -> None:
    blueprint = GridFrame(0.0, 0.0, 0.1, 10, 10)
    small = GridFrame(0.0, 0.0, 0.1, 6, 6)
    with pytest.raises(DflogError, match=r"sample block P4 .* lies outside the grid"):
        map_block("P4", 2, 3, 4, 5, blueprint, small)


def test_blueprint_on_a_shifted_finer_grid_and_refusing_a_unit_mistake() -> None:
    data = np.array([[100, 0, 0], [100, 0, -1]], np.int8)   # 0.1 m cells from (0, 0)
    blueprint = blueprint_from_grid(MapGrid(data, 0.1, 0.0, 0.0), "tiny")
    on_grid = blueprint_on(blueprint, GridFrame(0.05, 0.0, 0.05, 4, 2))
    # Grid cell centres x = 0.075, 0.125, 0.175, 0.225 fall in blueprint cols 0, 1, 1, 2.
    assert on_grid.tolist() == [[100, 0, 0, 0], [100, 0, 0, 0]]
    with pytest.raises(DflogError, match="differ by a factor 10"):
        blueprint_on(blueprint, GridFrame(0.0, 0.0, 1.0, 1, 1))
