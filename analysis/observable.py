"""The part of the blueprint a rig could have observed: its observable faces and the cells seen.

A map can only be asked to find the walls its sensors could reach. From every pose a reading was
taken at, each sensor's field of view is swept with rays through the blueprint raster; a ray
runs from the sensor to its maximum range or to the first occupied cell it enters, whichever
comes first. Every occupied cell is opaque here, glass and mirrors included: they are
boundaries the sonar echoes from, and a map is judged on boundaries, not on what a laser saw
through a window. The cells a ray crosses, and the occupied cell it stops in, are *seen*; the
occupied cells some ray stops in are the *observable faces* ``F``. The back of a wall, the
inside of a thick wall and the far side of an obstacle no sensor faced are not in ``F``.

Rays are spaced so that neighbours are at most half a cell apart at the sensor's maximum range
and stepped half a cell at a time, so no wall of the raster (at least two cells thick) is
jumped.
Sensor poses are quantised (``POSE_QUANTUM_M``, ``HEADING_QUANTUM_RAD``) before sweeping: a
stop-and-go station is then one view per sensor, and a long drive costs a view per few
centimetres, not one per reading.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np

from analysis.sync import PLACED, Placement
from dflog.world.blueprint import OCCUPIED, UNKNOWN, GridFrame
from dflog.world.se2 import compose_arrays

if TYPE_CHECKING:
    from analysis.rebuild.plan import BuildPlan, Sensor

POSE_QUANTUM_M = 0.02
HEADING_QUANTUM_RAD = math.radians(1.0)
_RAY_SPACING_CELLS = 0.5   # neighbouring rays at most this far apart at maximum range
# Samples along a ray: the raster draws every wall at least two cells thick, so a ray crossing
# one has at least three samples in it.
_STEP_CELLS = 0.5


@dataclass(frozen=True)
class View:
    """A sensor at a pose: its position and heading in the map frame (m, rad), the half-width
    of its field of view (rad; pi for all round) and its maximum range (m)."""

    x: float
    y: float
    heading: float
    half_fov: float
    max_range: float


@dataclass(frozen=True, eq=False)
class Observable:
    """``seen``: bool[H, W], the cells some ray crossed or stopped in; ``faces``: bool[H, W], the
    occupied cells some ray stopped in (the observable faces)."""

    seen: np.ndarray
    faces: np.ndarray


def observable(truth: np.ndarray, frame: GridFrame, views: Iterable[View]) -> Observable:
    """Sweep every view through the blueprint raster ``truth`` (-1/0/100 on ``frame``)."""
    opaque = np.ascontiguousarray(truth == OCCUPIED)
    seen = np.zeros(truth.shape, np.bool_)
    faces = np.zeros(truth.shape, np.bool_)
    res = frame.resolution
    step = _STEP_CELLS * res
    for view in views:
        count = max(2, math.ceil(2 * view.half_fov * view.max_range
                                 / (_RAY_SPACING_CELLS * res)) + 1)
        bearings = view.heading + np.linspace(-view.half_fov, view.half_fov, count)
        _sweep(view.x, view.y, np.cos(bearings), np.sin(bearings),
               math.ceil(view.max_range / step), step, frame.origin_x, frame.origin_y, res,
               opaque, seen, faces)
    return Observable(seen, faces)


@numba.njit(cache=True, nogil=True)
def _sweep(x: float, y: float, cos: np.ndarray, sin: np.ndarray, steps: int, step: float,
           origin_x: float, origin_y: float, res: float, opaque: np.ndarray, seen: np.ndarray,
           faces: np.ndarray) -> None:
    # Compiled: a shipped room's views march some two million samples, which numpy's
    # whole-array steps made a third of a study's time per recording.
    height, width = opaque.shape
    for ray in range(cos.shape[0]):
        for i in range(1, steps + 1):
            col = math.floor((x + cos[ray] * i * step - origin_x) / res)
            row = math.floor((y + sin[ray] * i * step - origin_y) / res)
            if col < 0 or col >= width or row < 0 or row >= height:
                break  # nothing beyond the grid's edge is known to be visible
            seen[row, col] = True
            if opaque[row, col]:
                faces[row, col] = True
                break


def faces_only(truth: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The blueprint raster with only its observable faces as walls: every other occupied cell
    (inside a wall, its back, an obstacle's unseen side) becomes unknown, so it is not scored.
    The truth of the "faces" wall convention."""
    out = truth.copy()
    out[(truth == OCCUPIED) & ~faces] = UNKNOWN
    return out


def quantised_views(x: np.ndarray, y: np.ndarray, heading: np.ndarray, half_fov: float,
                    max_range: float) -> list[View]:
    """One view per distinct sensor pose (positions to ``POSE_QUANTUM_M``, headings to
    ``HEADING_QUANTUM_RAD``) of a sensor of the given field of view and range."""
    keys = np.column_stack([np.round(np.asarray(x) / POSE_QUANTUM_M),
                            np.round(np.asarray(y) / POSE_QUANTUM_M),
                            np.round(np.mod(heading, 2 * math.pi) / HEADING_QUANTUM_RAD)])
    keys = keys[np.isfinite(keys).all(axis=1)]
    unique = np.unique(keys.astype(np.int64), axis=0)
    return [View(float(ix * POSE_QUANTUM_M), float(iy * POSE_QUANTUM_M),
                 float(ih * HEADING_QUANTUM_RAD), half_fov, max_range)
            for ix, iy, ih in unique]


def sensor_views(placements: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, float, float]]
                 ) -> list[View]:
    """The views of several sensors: each placement is (x, y, heading arrays of the sensor's
    poses in the map frame, half field of view, maximum range)."""
    views: list[View] = []
    for x, y, heading, half_fov, max_range in placements:
        views += quantised_views(x, y, heading, half_fov, max_range)
    return views


def plan_views(plan: BuildPlan) -> list[View]:
    """The views of a build: each sonar at the poses its readings were placed by (its cone's
    half-angle, its maximum range) and the laser at its scans' poses (its first to last beam,
    its maximum range). The views are the rig's, whatever the readings said: a no-echo reading
    still looked."""
    placements = []
    track = plan.track
    if plan.sonar_table is not None:
        frames, stamps = plan.sonar_table["frame_id"].astype(str), plan.sonar_table["stamp_ns"]
        for frame_id, sensor in plan.sonars.items():
            placements.append(_placed(track.interpolate(stamps[frames == frame_id]), sensor,
                                      sensor.model.half_angle if sensor.model else 0.0, 0.0))
    if plan.laser_topic is not None and plan.laser is not None:
        # The plan keeps a small recording's scans from its extent pass: read them only once.
        batches = (plan.laser_scans if plan.laser_scans is not None
                   else plan.recording.iter_scans(topic=plan.laser_topic))
        for scans in batches:
            sensor = plan.laser_for(scans)
            if sensor is None:
                continue
            last = scans.angle_min + (scans.ranges.shape[1] - 1) * scans.angle_increment
            placements.append(_placed(track.interpolate(scans.stamp_ns), sensor,
                                      abs(last - scans.angle_min) / 2,
                                      (scans.angle_min + last) / 2))
    return sensor_views([p for p in placements if p[0].size])


def _placed(placement: Placement, sensor: Sensor, half_fov: float, centre: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    placed = placement.status == PLACED
    x, y, heading = compose_arrays(placement.x[placed], placement.y[placed],
                                   placement.theta[placed], sensor.mount_x, sensor.mount_y,
                                   sensor.mount_yaw + centre)
    return x, y, heading, half_fov, sensor.max_range
