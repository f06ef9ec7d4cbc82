"""SE(2) registration of a map onto a reference grid: a coarse correlative search, then the
chamfer distance refined.

``register(points, target, frame)`` finds the transform ``T = (x, y, yaw)`` that lays the
map's points (cell centres in the map's own frame, metres) onto the occupied cells ``target``
of the reference grid on ``frame``: a point ``p`` of the map lies at ``R(yaw) p + (x, y)``.

1. **Coarse, correlative** (Olson's correlative scan matching, on grids): both sides at a
   coarse cell ``c`` (the longer of the reference's side and the map's span over
   ``COARSE_CELLS``, a whole number of fine cells); the reference's cells max-pooled (a thin
   wall survives) and dilated by one coarse cell. For every rotation, ``yaw`` in steps of
   ``2 c / r`` (``r`` the farthest point from the map's centroid, so no point lies more than
   one coarse cell from where the nearest step puts it, which the dilation absorbs), the
   rotated points are binned and cross-correlated with the reference by FFT: every
   translation at once, ``O(n log n)`` a rotation where a brute force over a distance
   transform is ``O(n * shifts)``.
2. **Refined on the chamfer distance**: from the best few rotations (``CANDIDATES``, at least
   three steps apart), Nelder-Mead (``scipy.optimize``) on the mean distance of the points to
   the reference's nearest occupied cell (``scipy.ndimage.distance_transform_edt``, bilinear
   between cell centres), each distance truncated at ``2 c`` so that clutter the reference
   does not hold does not pull the map (``COARSE_POINTS`` points); the lowest mean wins and is
   refined again on ``REFINE_POINTS`` points with the distances truncated at ``REFINE_CELLS``
   fine cells.

``residual`` measures a transform on every point, untruncated: the mean distance (m) and the
share of points within one cell of an occupied reference cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dflog.errors import DflogError
from dflog.world.blueprint import GridFrame

COARSE_CELLS = 96            # the reference's longer side, in coarse cells
CANDIDATES = 6               # rotations refined on the chamfer distance
REFINE_CELLS = 3.0           # the final truncation of a point's distance, in fine cells
COARSE_POINTS = 4000         # points binned at each rotation
REFINE_POINTS = 20000        # points the chamfer refinement measures
_SEED = 0                    # the point subsample is the same on every run


@dataclass(frozen=True)
class Transform:
    """A map's pose on the reference: a map point ``p`` lies at ``R(yaw) p + (x, y)``
    (metres, radians)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def apply(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map points (x, y) onto the reference, element-wise."""
        cos, sin = math.cos(self.yaw), math.sin(self.yaw)
        return cos * x - sin * y + self.x, sin * x + cos * y + self.y

    def inverse(self) -> Transform:
        """The transform that takes the reference back onto the map."""
        cos, sin = math.cos(self.yaw), math.sin(self.yaw)
        return Transform(-(cos * self.x + sin * self.y), sin * self.x - cos * self.y, -self.yaw)

    @property
    def is_identity(self) -> bool:
        """Whether the transform moves nothing."""
        return self.x == 0.0 and self.y == 0.0 and self.yaw == 0.0


def residual(points: np.ndarray, target: np.ndarray, frame: GridFrame,
             transform: Transform) -> tuple[float, float]:
    """(mean distance in m, share within one cell) of ``points`` (map frame) laid by
    ``transform`` onto the occupied cells ``target`` of ``frame``; a point off the grid counts
    at its distance to the grid's nearest cell plus how far off it lies."""
    distance = _distance_field(target, frame.resolution)
    d = _distances(distance, frame, points, transform, truncate=math.inf)
    return float(d.mean()), float(np.mean(d <= frame.resolution * (1 + 1e-9)))


def register(points: np.ndarray, target: np.ndarray, frame: GridFrame) -> Transform:
    """The transform laying ``points`` float[N, 2] (map frame, m) onto the occupied cells
    ``target`` bool[H, W] of ``frame`` (see the module docstring). DflogError when either side
    holds nothing to match."""
    if len(points) == 0:
        raise DflogError("the map has no occupied cell to align")
    if not target.any():
        raise DflogError("the reference has no occupied cell to align onto")
    rng = np.random.default_rng(_SEED)
    coarse = _subsample(points, COARSE_POINTS, rng)
    fine = _subsample(points, REFINE_POINTS, rng)
    centroid = coarse.mean(axis=0)
    spread = float(np.max(np.hypot(*(coarse - centroid).T)))
    # the larger of the two sides sets the coarse cell, so that neither makes the search slow
    factor = max(1, math.ceil(max(*target.shape, 2 * spread / frame.resolution)
                              / COARSE_CELLS))
    cell = factor * frame.resolution
    reach = spread + cell
    candidates = _correlate(coarse, centroid, reach, _pooled(target, factor), frame, cell)
    distance = _distance_field(target, frame.resolution)
    refined = [_refine(distance, frame, coarse, start, reach, 2 * cell, cell)
               for start in candidates]
    best = min(refined, key=lambda found: float(
        _distances(distance, frame, coarse, found, 2 * cell).mean()))
    return _refine(distance, frame, fine, best, reach, REFINE_CELLS * frame.resolution,
                   frame.resolution)


def _subsample(points: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    if len(points) <= count:
        return np.asarray(points, np.float64)
    return np.asarray(points, np.float64)[rng.choice(len(points), count, replace=False)]


def _pooled(target: np.ndarray, factor: int) -> np.ndarray:
    """The reference at ``factor`` times its cell: max-pooled (a wall anywhere in a coarse
    cell fills it), then weighted 2 on those cells and 1 on the coarse cells around them."""
    from scipy import ndimage

    height = -(-target.shape[0] // factor) * factor
    width = -(-target.shape[1] // factor) * factor
    padded = np.zeros((height, width), bool)
    padded[:target.shape[0], :target.shape[1]] = target
    pooled = padded.reshape(height // factor, factor, width // factor, factor).any(axis=(1, 3))
    return pooled.astype(np.float64) + ndimage.binary_dilation(pooled, np.ones((3, 3), bool))


def _correlate(points: np.ndarray, centroid: np.ndarray, reach: float, score: np.ndarray,
               frame: GridFrame, cell: float) -> list[Transform]:
    """The best translation at every rotation (FFT cross-correlation of the binned rotated
    points with ``score``), and the ``CANDIDATES`` best rotations at least three steps apart."""
    from scipy import fft

    size = math.ceil(2 * reach / cell) + 1
    shape = (fft.next_fast_len(score.shape[0] + size), fft.next_fast_len(score.shape[1] + size))
    reference = fft.rfft2(score, shape)
    step = 2 * cell / reach
    yaws = np.arange(-math.pi, math.pi, step)
    centred = points - centroid
    best: list[tuple[float, float, int, int]] = []
    for yaw in yaws:
        cos, sin = math.cos(yaw), math.sin(yaw)
        cols = np.floor((cos * centred[:, 0] - sin * centred[:, 1] + reach) / cell).astype(int)
        rows = np.floor((sin * centred[:, 0] + cos * centred[:, 1] + reach) / cell).astype(int)
        binned = np.bincount(rows * size + cols, minlength=size * size).reshape(size, size)
        # correlation, not convolution: the conjugate of the source's spectrum
        surface = fft.irfft2(np.conj(fft.rfft2(binned, shape)) * reference, shape)
        index = int(np.argmax(surface))
        best.append((float(surface.flat[index]), float(yaw), *divmod(index, shape[1])))
    chosen: list[Transform] = []
    taken: list[float] = []
    for _, yaw, row, col in sorted(best, key=lambda item: -item[0]):
        if any(abs(math.remainder(yaw - other, 2 * math.pi)) < 3 * step for other in taken):
            continue
        # a shift past the reference's end wrapped round: it is a negative one
        dy = row if row < score.shape[0] else row - shape[0]
        dx = col if col < score.shape[1] else col - shape[1]
        offset = np.array([frame.origin_x + dx * cell + reach,
                           frame.origin_y + dy * cell + reach])
        cos, sin = math.cos(yaw), math.sin(yaw)
        turned = np.array([cos * centroid[0] - sin * centroid[1],
                           sin * centroid[0] + cos * centroid[1]])
        x, y = offset - turned
        chosen.append(Transform(float(x), float(y), yaw))
        taken.append(yaw)
        if len(chosen) == CANDIDATES:
            break
    return chosen


def _distance_field(target: np.ndarray, resolution: float) -> np.ndarray:
    """Distance (m) from every cell centre to the nearest occupied cell of ``target``."""
    from scipy import ndimage

    return ndimage.distance_transform_edt(~target) * resolution


def _distances(distance: np.ndarray, frame: GridFrame, points: np.ndarray,
               transform: Transform, truncate: float) -> np.ndarray:
    """Each point's distance (m) to the nearest occupied cell once laid by ``transform``:
    bilinear between cell centres, at most ``truncate``; a point off the grid adds how far off
    it lies to the distance at the grid's edge."""
    from scipy import ndimage

    x, y = transform.apply(points[:, 0], points[:, 1])
    col = (x - frame.origin_x) / frame.resolution - 0.5
    row = (y - frame.origin_y) / frame.resolution - 0.5
    clipped_col = np.clip(col, 0, distance.shape[1] - 1)
    clipped_row = np.clip(row, 0, distance.shape[0] - 1)
    inside = ndimage.map_coordinates(distance, [clipped_row, clipped_col], order=1)
    off = np.hypot(col - clipped_col, row - clipped_row) * frame.resolution
    return np.minimum(inside + off, truncate)


def _refine(distance: np.ndarray, frame: GridFrame, points: np.ndarray, start: Transform,
            reach: float, truncate: float, scale: float) -> Transform:
    """Nelder-Mead from ``start`` on the mean truncated distance; the yaw is optimised as the
    arc ``reach * yaw`` so that all three parameters are metres, the first simplex ``scale``
    wide."""
    from scipy import optimize

    def cost(v: np.ndarray) -> float:
        return float(_distances(distance, frame, points, Transform(v[0], v[1], v[2] / reach),
                                truncate).mean())

    origin = np.array([start.x, start.y, start.yaw * reach])
    simplex = np.vstack([origin, origin + np.diag([scale, scale, scale])])
    found = optimize.minimize(cost, origin, method="Nelder-Mead",
                              options={"initial_simplex": simplex,
                                       "xatol": frame.resolution / 100, "fatol": 1e-7,
                                       "maxiter": 400})
    x, y, arc = found.x
    return Transform(float(x), float(y), math.remainder(float(arc) / reach, 2 * math.pi))
