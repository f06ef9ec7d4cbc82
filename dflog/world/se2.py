"""SE(2): planar poses (x, y, theta) and angles, the one home of pose composition and angle
wrapping for drivers, emulators, the simulator, importers and the analysis.

Angles are radians; ``wrap_angle`` maps to [-pi, pi). ``compose(a, b)`` is a followed by b, with
b expressed in a's frame (a * b in SE(2)); ``between(a, b) = a^-1 * b``.
"""

from __future__ import annotations

import math

import numpy as np

Pose = tuple[float, float, float]
TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """An angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi


def wrap_angles(angle: np.ndarray | float) -> np.ndarray:
    """Angles (any shape) wrapped to [-pi, pi), as float64."""
    return (np.asarray(angle, dtype=np.float64) + np.pi) % TWO_PI - np.pi


def compose(base: Pose, local: Pose) -> Pose:
    """``base`` followed by ``local`` (a pose expressed in the frame of ``base``)."""
    c, s = math.cos(base[2]), math.sin(base[2])
    return (base[0] + c * local[0] - s * local[1], base[1] + s * local[0] + c * local[1],
            wrap_angle(base[2] + local[2]))


def inverse(pose: Pose) -> Pose:
    """The pose that undoes ``pose``: ``compose(pose, inverse(pose)) == (0, 0, 0)``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (-c * pose[0] - s * pose[1], s * pose[0] - c * pose[1], wrap_angle(-pose[2]))


def between(origin: Pose, pose: Pose) -> Pose:
    """``pose`` expressed in the frame of ``origin`` (origin^-1 * pose)."""
    return compose(inverse(origin), pose)


def compose_arrays(x: np.ndarray, y: np.ndarray, theta: np.ndarray, local_x: np.ndarray | float,
                   local_y: np.ndarray | float, local_theta: np.ndarray | float,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``compose`` over arrays (broadcast): e.g. robot poses composed with a sensor mount."""
    cos, sin = np.cos(theta), np.sin(theta)
    return (x + cos * local_x - sin * local_y, y + sin * local_x + cos * local_y,
            wrap_angles(theta + local_theta))
