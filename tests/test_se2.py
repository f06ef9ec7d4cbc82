"""SE(2) composition and angle wrapping: the one module every layer uses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dflog.world.se2 import between, compose, compose_arrays, inverse, wrap_angle, wrap_angles


def test_inverse_undoes_a_pose():
    pose = (1.0, -2.0, 0.7)
    assert compose(pose, inverse(pose)) == pytest.approx((0.0, 0.0, 0.0))
    assert inverse((1.0, 0.0, math.pi / 2)) == pytest.approx((0.0, 1.0, -math.pi / 2))


def test_compose_by_hand():
    assert compose((1.0, 0.0, math.pi / 2), (0.5, 0.0, 0.0)) == pytest.approx(
        (1.0, 0.5, math.pi / 2))
    assert compose((0.0, 0.0, 3.0), (0.0, 0.0, 0.5))[2] == pytest.approx(3.5 - 2 * math.pi)


def test_compose_arrays() -> None:
    # robot at (1, 2) facing +y; a sensor 0.2 m ahead and 0.1 m to the left, looking left
    x, y, yaw = compose_arrays(np.array([1.0]), np.array([2.0]), np.array([math.pi / 2]),
                              0.2, 0.1, math.pi / 2)
    np.testing.assert_allclose([x[0], y[0]], [0.9, 2.2])
    np.testing.assert_allclose(yaw, [-math.pi])  # pi wraps to -pi


def test_wrap_angles() -> None:
    np.testing.assert_allclose(wrap_angles(np.array([3 * math.pi / 2, -3 * math.pi / 2, 0.1])),
                               [-math.pi / 2, math.pi / 2, 0.1])


def test_between_is_the_pose_in_the_origin_frame():
    origin, pose = (1.0, 2.0, math.pi / 2), (1.0, 3.0, math.pi)
    assert between(origin, pose) == pytest.approx((1.0, 0.0, math.pi / 2))
    assert compose(origin, between(origin, pose)) == pytest.approx((*pose[:2], -math.pi))


def test_wrap_angle_scalar_matches_the_array_form():
    for angle in (-7.0, -math.pi, 0.0, math.pi, 4.0, 100.0):
        assert wrap_angle(angle) == pytest.approx(float(wrap_angles(angle)))
        assert -math.pi <= wrap_angle(angle) < math.pi
