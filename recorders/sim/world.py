"""The simulated world: a blueprint's walls, windows and obstacles as line segments, and 2D ray
casting against them that knows each hit's material and angle of incidence.

The sensors see the surfaces the blueprint rasterises, not its centre lines. A ``polygon``
feature is its outline, the closing edge back to its first point included. A ``segment``
feature of thickness t (the blueprint's ``segment_thickness``) is a wall t wide: each edge of
its polyline becomes the outline of a t-wide rectangle, its two faces t/2 either side of the
edge and a cap across each end, the edge lengthened by t/2 at both ends. That is the footprint
``dflog.world.blueprint`` rasterises along the walls, with square ends where the raster's are
round; at a joint the two rectangles overlap over a t x t square round the corner point, so no
ray slips between them, and the caps and faces inside another rectangle are never the nearest
hit of a ray from outside. Thickness 0 leaves each edge as its one centre line.

Casting is compiled with numba: a 10-minute session casts some fifteen million laser rays,
about five times faster than the equivalent numpy broadcast over rays x segments (measured on
682 rays x 80 segments).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from dflog.errors import ConfigError
from dflog.world.blueprint import MATERIALS

# Material codes: indices into the blueprint's MATERIALS.
WALL, GLASS, ABSORBENT, OBSTACLE, MIRROR = (
    MATERIALS.index(name) for name in ("wall", "glass", "absorbent", "obstacle", "mirror"))
NO_MATERIAL = 255  # the material code of a ray that hit nothing

_MIN_SEGMENT_LENGTH = 1e-9  # metres; shorter edges (repeated points) are dropped
_MIN_HIT_DISTANCE = 1e-9  # metres; a ray does not hit the surface it starts on


@dataclass(frozen=True)
class Hits:
    """The nearest surface along each ray.

    ``distance`` is +inf, ``segment`` -1, ``material`` NO_MATERIAL and ``incidence`` NaN for a ray
    that hit nothing within range. ``incidence`` is the angle between the ray and the surface
    normal, in [0, pi/2] radians: 0 hits the surface head on, pi/2 grazes it.
    """

    distance: np.ndarray  # float64[N], metres
    segment: np.ndarray  # int64[N]
    material: np.ndarray  # uint8[N], index into MATERIALS
    incidence: np.ndarray  # float64[N], radians


@numba.njit(cache=True, nogil=True)
def _cast(ox: float, oy: float, angles: np.ndarray, segments: np.ndarray, materials: np.ndarray,
          skip: np.ndarray, max_range: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = angles.shape[0]
    distance = np.full(n, np.inf)
    segment = np.full(n, -1, np.int64)
    cos_incidence = np.full(n, np.nan)
    for i in range(n):
        dx = np.cos(angles[i])
        dy = np.sin(angles[i])
        best = max_range
        best_j = -1
        for j in range(segments.shape[0]):
            if skip[materials[j]]:
                continue
            ax = segments[j, 0]
            ay = segments[j, 1]
            ex = segments[j, 2] - ax
            ey = segments[j, 3] - ay
            denominator = dx * ey - dy * ex
            if denominator == 0.0:
                continue  # parallel: a ray along a segment does not see it
            wx = ax - ox
            wy = ay - oy
            t = (wx * ey - wy * ex) / denominator
            if t <= _MIN_HIT_DISTANCE or t > best:
                continue
            u = (wx * dy - wy * dx) / denominator
            if u < 0.0 or u > 1.0:
                continue
            best = t
            best_j = j
        if best_j >= 0:
            ex = segments[best_j, 2] - segments[best_j, 0]
            ey = segments[best_j, 3] - segments[best_j, 1]
            distance[i] = best
            segment[i] = best_j
            # |ray x edge| / |edge| = sin(ray, surface) = cos(incidence)
            cos_incidence[i] = min(1.0, abs(dx * ey - dy * ex) / np.sqrt(ex * ex + ey * ey))
    return distance, segment, cos_incidence


def _outlines(edges: np.ndarray, thickness: float) -> np.ndarray:
    """The outline of each edge's footprint: float64[4 n, 4], per edge (ax, ay, bx, by) its
    left face, the cap at b, its right face and the cap at a, in that order round it.

    The footprint is the edge lengthened by thickness / 2 at both ends and widened by
    thickness / 2 to either side, so the rectangles of two edges meeting at a point overlap
    over the square of side ``thickness`` round it.
    """
    a, b = edges[:, :2], edges[:, 2:]
    along = (b - a) / np.hypot(*(b - a).T)[:, None]
    half = thickness / 2.0
    across = half * np.stack([-along[:, 1], along[:, 0]], axis=1)  # to the edge's left
    start, end = a - half * along, b + half * along
    corners = [start + across, end + across, end - across, start - across]
    sides = [np.hstack([corners[k], corners[(k + 1) % 4]]) for k in range(4)]
    return np.stack(sides, axis=1).reshape(-1, 4)


class World:
    """Line segments with a material each, and ray casting against them."""

    def __init__(self, segments: np.ndarray, materials: np.ndarray,
                 feature_names: Sequence[str]) -> None:
        """``segments`` float64[M, 4] as (ax, ay, bx, by); ``materials`` uint8[M] indices into
        MATERIALS; ``feature_names`` the blueprint feature each segment came from."""
        self.segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
        self.materials = np.ascontiguousarray(materials, dtype=np.uint8)
        self.feature_names = tuple(feature_names)
        if not len(self.segments) == len(self.materials) == len(self.feature_names):
            raise ValueError("segments, materials and feature_names differ in length")

    @classmethod
    def from_features(cls, features: Iterable[Any], source: str = "<features>",
                      thickness: float = 0.0) -> World:
        """Build the world from blueprint features (``kind``, ``material``, ``points``, ``name``).

        ``thickness`` (m) is the width of every ``segment`` feature: its edges become the outlines
        of rectangles that wide (see the module docstring). The default 0 keeps each edge as its
        centre line, the world as it was before walls had faces; ``from_blueprint`` passes the
        blueprint's ``segment_thickness``. Every surface keeps its feature's material and name.

        A DflogError names the feature whose kind or material is unknown or whose points are not
        a (k >= 2, 2) array, or a negative thickness.
        """
        if not thickness >= 0.0:
            raise ConfigError(f"{source}: segment thickness {thickness!r} m, expected >= 0")
        segments: list[np.ndarray] = []
        materials: list[int] = []
        names: list[str] = []
        for number, feature in enumerate(features):
            label = f"{source}: feature {number} ({feature.name!r})"
            if feature.material not in MATERIALS:
                raise ConfigError(f"{label}: material {feature.material!r}, "
                                  f"expected one of {', '.join(MATERIALS)}")
            points = np.asarray(feature.points, dtype=np.float64)
            if points.ndim != 2 or points.shape[1] != 2 or len(points) < 2:
                raise ConfigError(f"{label}: points of shape {points.shape}, expected (k >= 2, 2)")
            if feature.kind == "polygon":
                points = np.vstack([points, points[:1]])
            elif feature.kind != "segment":
                raise ConfigError(f"{label}: kind {feature.kind!r}, expected segment or polygon")
            edges = np.hstack([points[:-1], points[1:]])
            edges = edges[np.hypot(edges[:, 2] - edges[:, 0], edges[:, 3] - edges[:, 1])
                          > _MIN_SEGMENT_LENGTH]
            if feature.kind == "segment" and thickness > 0.0:
                edges = _outlines(edges, thickness)
            segments.append(edges)
            materials += [MATERIALS.index(feature.material)] * len(edges)
            names += [feature.name] * len(edges)
        stacked = np.vstack(segments) if segments else np.zeros((0, 4))
        return cls(stacked, np.array(materials, np.uint8), names)

    @classmethod
    def from_blueprint(cls, blueprint: Any) -> World:
        """The world of a ``dflog.world.blueprint.Blueprint``: every feature, with its material,
        its ``segment`` features as wide as the blueprint's ``segment_thickness``."""
        return cls.from_features(blueprint.features, source=f"blueprint {blueprint.name!r}",
                                 thickness=blueprint.segment_thickness)

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Distance (m) from each point of ``xy`` float[N, 2] to the nearest segment
        (+inf in an empty world): from a point outside every feature, its distance to the
        nearest surface, a wall's face rather than its centre line."""
        points = np.asarray(xy, np.float64).reshape(-1, 1, 2)
        a, b = self.segments[None, :, :2], self.segments[None, :, 2:]
        edge = b - a
        t = np.clip(np.sum((points - a) * edge, axis=2) / np.sum(edge * edge, axis=2), 0.0, 1.0)
        nearest = np.linalg.norm(points - (a + t[..., None] * edge), axis=2)
        return nearest.min(axis=1, initial=np.inf)

    def cast(self, x: float, y: float, angles: np.ndarray, max_range: float,
             skip: Iterable[int] = ()) -> Hits:
        """The nearest hit within ``max_range`` of each ray from (x, y) at world-frame ``angles``
        (radians), ignoring surfaces whose material is in ``skip`` (MATERIALS indices)."""
        skip_mask = np.zeros(len(MATERIALS), np.bool_)
        skip_mask[list(skip)] = True
        distance, segment, cos_incidence = _cast(
            float(x), float(y), np.ascontiguousarray(angles, dtype=np.float64).ravel(),
            self.segments, self.materials, skip_mask, float(max_range))
        material = np.full(distance.shape, NO_MATERIAL, np.uint8)
        hit = segment >= 0
        material[hit] = self.materials[segment[hit]]
        return Hits(distance, segment, material, np.arccos(cos_incidence))
