"""Observable faces: rays through a hand-made raster, and the boundary scores against them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.metrics import BOUNDARY_NAMES, blueprint_metrics, boundary_scores, clamped_scores
from analysis.observable import View, faces_only, observable, quantised_views
from dflog.world.blueprint import GridFrame

OCC, FREE, UNK = 100, 0, -1
FRAME = GridFrame(0.0, 0.0, 0.1, 20, 20)  # 2 x 2 m, 0.1 m cells


def wall_room() -> np.ndarray:
    """Free floor with a wall two cells thick in columns 10-11 (x 1.0-1.2 m), unknown beyond."""
    truth = np.full((20, 20), FREE, np.int8)
    truth[:, 10:12] = OCC
    truth[:, 12:] = UNK
    return truth


def test_a_ray_sees_the_near_face_of_a_wall_and_not_the_cells_behind() -> None:
    # A narrow view along row 10 (y 1.05) from x 0.55 looks east at the wall.
    seen = observable(wall_room(), FRAME, [View(0.55, 1.05, 0.0, 1e-3, 2.0)])
    assert np.argwhere(seen.faces).tolist() == [[10, 10]]  # the near face, not column 11
    assert np.nonzero(seen.seen[10])[0].tolist() == [5, 6, 7, 8, 9, 10]
    assert seen.seen.sum() == 6


def test_a_wall_out_of_range_is_not_observable() -> None:
    seen = observable(wall_room(), FRAME, [View(0.55, 1.05, 0.0, 1e-3, 0.3)])
    assert not seen.faces.any()
    # 0.3 m in half-cell steps reaches x 0.85: cells 5 to 8.
    assert np.nonzero(seen.seen[10])[0].tolist() == [5, 6, 7, 8]


def test_a_view_facing_away_sees_no_face() -> None:
    seen = observable(wall_room(), FRAME, [View(0.55, 1.05, math.pi, 1e-3, 2.0)])
    assert not seen.faces.any()  # the ray leaves the grid at x = 0


def test_a_wide_view_sees_the_whole_face_it_spans() -> None:
    # From (0.55, 1.05), the edge rays at atan(0.40 / 0.45) meet the face x = 1.0 at
    # y = 0.65 and 1.45: rows 6 to 14, every one of them.
    half = math.atan2(0.40, 0.45)
    seen = observable(wall_room(), FRAME, [View(0.55, 1.05, 0.0, half, 3.0)])
    rows = np.nonzero(seen.faces[:, 10])[0]
    assert rows.tolist() == list(range(6, 15))
    assert not seen.faces[:, 11].any()


def test_faces_only_keeps_the_faces_as_walls_and_unscores_the_rest() -> None:
    truth = wall_room()
    faces = np.zeros(truth.shape, bool)
    faces[5:15, 10] = True
    out = faces_only(truth, faces)
    assert (out[5:15, 10] == OCC).all() and (out[:, 11] == UNK).all()
    assert (out[:5, 10] == UNK).all() and (out[:, :10] == FREE).all()


def test_poses_are_quantised_to_distinct_views() -> None:
    views = quantised_views(np.array([1.0, 1.004, 1.5]), np.array([2.0, 2.0, 2.0]),
                            np.array([0.0, 0.001, 0.0]), 0.3, 4.0)
    assert [(v.x, v.y) for v in views] == [(1.0, 2.0), (1.5, 2.0)]
    assert all(v.half_fov == 0.3 and v.max_range == 4.0 for v in views)


def boundary_case() -> tuple[np.ndarray, np.ndarray]:
    """The wall room with its near face observable in rows 5-14 (10 cells)."""
    truth = wall_room()
    faces = np.zeros(truth.shape, bool)
    faces[5:15, 10] = True
    return truth, faces


def test_a_map_one_cell_in_front_of_the_face_scores_zero_exact_and_one_at_k1() -> None:
    truth, faces = boundary_case()
    prob = np.full(truth.shape, 0.2)
    prob[5:15, 9] = 0.9  # the wall drawn one cell short, on free floor
    scores = boundary_scores(prob, truth, faces)
    assert scores["boundary_precision_k0"] == 0.0 and scores["boundary_recall_k0"] == 0.0
    assert scores["boundary_f_k0"] == 0.0
    assert scores["boundary_precision_k1"] == 1.0 and scores["boundary_recall_k1"] == 1.0
    assert scores["boundary_f_k1"] == 1.0


def test_marks_inside_the_wall_are_right_and_clutter_is_wrong() -> None:
    truth, faces = boundary_case()
    prob = np.full(truth.shape, 0.2)
    prob[5:10, 10] = 0.9   # half the face: 5 of 10
    prob[5:10, 11] = 0.9   # the wall's inside, no sensor sees it: not an error
    prob[2, 3] = 0.9       # clutter on free floor, 7 cells from the face
    scores = boundary_scores(prob, truth, faces)
    assert scores["boundary_precision_k0"] == pytest.approx(10 / 11)
    assert scores["boundary_recall_k0"] == pytest.approx(5 / 10)
    expected_f = 2 * (10 / 11) * 0.5 / (10 / 11 + 0.5)
    assert scores["boundary_f_k0"] == pytest.approx(expected_f)
    # Within 3 cells the face's rows 5-9 reach rows 10-12 of column 10 too (distance 1-3).
    assert scores["boundary_recall_k3"] == pytest.approx(8 / 10)
    assert scores["boundary_precision_k3"] == pytest.approx(10 / 11)


def test_a_map_that_marks_nothing_finds_no_face() -> None:
    truth, faces = boundary_case()
    scores = boundary_scores(np.full(truth.shape, 0.2), truth, faces)
    assert math.isnan(scores["boundary_precision_k1"])
    assert scores["boundary_recall_k1"] == 0.0 and scores["boundary_f_k1"] == 0.0


def test_the_blueprint_itself_is_a_perfect_boundary_map() -> None:
    truth, faces = boundary_case()
    prob = np.where(truth == OCC, 1.0, 0.0)
    scores = boundary_scores(prob, truth, faces)
    assert all(scores[name] == 1.0 for name in BOUNDARY_NAMES)


def test_without_faces_the_boundary_scores_are_nan() -> None:
    truth, _ = boundary_case()
    values = blueprint_metrics(np.full(truth.shape, 0.5), np.zeros(truth.shape, bool), truth,
                               0.1)
    assert all(math.isnan(values[name]) for name in BOUNDARY_NAMES)


def test_one_clamp_for_every_map() -> None:
    truth = np.array([[OCC, FREE]], np.int8)
    hard = np.array([[0.0, 0.0]])       # certain, and wrong on the wall
    scores = clamped_scores(hard, truth, (0.02, 0.98))
    # MATCH: 1 + (log2 0.02 + log2 0.98) / 2; Brier: ((0.02 - 1)^2 + 0.02^2) / 2.
    assert scores["match_bits_clamped"] == pytest.approx(
        1 + (math.log2(0.02) + math.log2(0.98)) / 2)
    assert scores["brier_clamped"] == pytest.approx((0.98 ** 2 + 0.02 ** 2) / 2)
