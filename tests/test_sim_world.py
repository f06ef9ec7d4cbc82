"""Ray casting of the simulated world against hand-computed hits."""

from __future__ import annotations

import numpy as np
import pytest

from dflog.errors import ConfigError
from dflog.world.blueprint import Feature
from recorders.sim.world import ABSORBENT, GLASS, NO_MATERIAL, WALL, World


def room(half: float = 2.0) -> Feature:
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    return Feature("polygon", "wall", corners, "room")


def test_polygon_closes_and_segment_chains() -> None:
    pane = Feature("segment", "glass", np.array([[1.0, -1.0], [1.0, 0.0], [1.0, 1.0]]), "window")
    world = World.from_features([room(), pane])
    assert world.segments.shape == (6, 4)
    np.testing.assert_array_equal(world.segments[3], [-2.0, 2.0, -2.0, -2.0])  # closing edge
    np.testing.assert_array_equal(world.materials, [WALL] * 4 + [GLASS] * 2)
    assert world.feature_names == ("room",) * 4 + ("window",) * 2


def test_repeated_closing_point_gives_no_zero_length_edge() -> None:
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]])
    world = World.from_features([Feature("polygon", "obstacle", square, "box")])
    assert len(world.segments) == 4


def test_head_on_and_oblique_hits() -> None:
    world = World.from_features([room()])
    angles = np.array([0.0, np.arctan2(1.0, 2.0), np.pi / 2, np.pi])
    hits = world.cast(0.0, 0.0, angles, 10.0)
    np.testing.assert_allclose(hits.distance, [2.0, np.sqrt(5.0), 2.0, 2.0])
    # The ray to (2, 1) meets the wall x = 2 at atan(1/2) from its normal.
    np.testing.assert_allclose(hits.incidence, [0.0, np.arctan(0.5), 0.0, 0.0], atol=1e-7)
    np.testing.assert_array_equal(hits.material, [WALL] * 4)
    np.testing.assert_array_equal(hits.segment, [1, 1, 2, 3])


def test_off_centre_origin() -> None:
    world = World.from_features([room()])
    hits = world.cast(0.5, -1.0, np.array([np.pi / 4]), 10.0)
    # From (0.5, -1) at 45 deg the ray meets the wall x = 2 at (2, 0.5), 1.5 sqrt 2 away.
    np.testing.assert_allclose(hits.distance, [1.5 * np.sqrt(2.0)])
    np.testing.assert_allclose(hits.incidence, [np.pi / 4])


def test_nearest_material_and_skipping_it() -> None:
    pane = Feature("segment", "glass", np.array([[1.0, -1.0], [1.0, 1.0]]), "window")
    world = World.from_features([room(), pane])
    first = world.cast(0.0, 0.0, np.array([0.0]), 10.0)
    assert first.distance[0] == pytest.approx(1.0)
    assert first.material[0] == GLASS
    behind = world.cast(0.0, 0.0, np.array([0.0]), 10.0, skip=(GLASS,))
    assert behind.distance[0] == pytest.approx(2.0)
    assert behind.material[0] == WALL


def test_no_hit_within_range() -> None:
    world = World.from_features([room()])
    hits = world.cast(0.0, 0.0, np.array([0.0, 1.0]), 1.5)
    assert np.isinf(hits.distance).all()
    np.testing.assert_array_equal(hits.segment, [-1, -1])
    np.testing.assert_array_equal(hits.material, [NO_MATERIAL, NO_MATERIAL])
    assert np.isnan(hits.incidence).all()


def test_ray_from_a_surface_does_not_hit_it_and_parallel_rays_miss() -> None:
    wall = Feature("segment", "absorbent", np.array([[0.0, 0.0], [0.0, 1.0]]), "curtain")
    world = World.from_features([wall])
    hits = world.cast(0.0, 0.5, np.array([0.0, np.pi / 2]), 10.0)
    np.testing.assert_array_equal(hits.segment, [-1, -1])
    hits = world.cast(-1.0, 0.5, np.array([0.0]), 10.0)
    assert hits.distance[0] == pytest.approx(1.0)
    assert hits.material[0] == ABSORBENT


def test_matches_a_brute_force_oracle() -> None:
    rng = np.random.default_rng(3)
    features = [Feature("segment", "wall", rng.uniform(-3, 3, (2, 2)), f"s{i}")
                for i in range(25)]
    world = World.from_features(features)
    angles = rng.uniform(-np.pi, np.pi, 200)
    hits = world.cast(0.1, -0.2, angles, 4.0)
    for angle, distance in zip(angles, hits.distance, strict=True):
        direction = np.array([np.cos(angle), np.sin(angle)])
        best = np.inf
        for feature in features:
            a, b = feature.points
            # Solve origin + t direction = a + u (b - a).
            matrix = np.column_stack([direction, a - b])
            if abs(np.linalg.det(matrix)) < 1e-12:
                continue
            t, u = np.linalg.solve(matrix, a - np.array([0.1, -0.2]))
            if 0 < t <= 4.0 and 0 <= u <= 1:
                best = min(best, t)
        assert distance == pytest.approx(best)


@pytest.mark.parametrize(("feature", "expected"), [
    (Feature("segment", "brick", np.zeros((2, 2)), "w"), "material 'brick'"),
    (Feature("circle", "wall", np.zeros((2, 2)), "w"), "kind 'circle'"),
    (Feature("segment", "wall", np.zeros((1, 2)), "w"), "points of shape (1, 2)"),
])
def test_bad_features_are_named(feature: Feature, expected: str) -> None:
    with pytest.raises(ConfigError, match=r"plan: feature 0 \('w'\).*" + expected.replace(
            "(", r"\(").replace(")", r"\)")):
        World.from_features([feature], source="plan")


def test_clearance_is_the_distance_to_the_nearest_segment() -> None:
    world = World.from_features([room()])
    np.testing.assert_allclose(world.clearance(np.array([[0.0, 0.0], [1.5, 0.0], [3.0, 3.0]])),
                               [2.0, 0.5, np.sqrt(2.0)])
    assert np.isinf(World.from_features([]).clearance(np.zeros((1, 2)))).all()
