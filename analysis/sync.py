"""Synchronisation: the pose of each sensor at each reading's measurement time.

A recording's channels are sampled independently, so every reading is placed with the robot
pose interpolated in SE(2) at its ``header.stamp`` (linear in x and y, shortest angle in theta),
then composed with the sensor's mounting pose. Readings the pose track cannot place and readings
the sensor model must not use are classified, never dropped silently: each gets one reason code
(``REASONS``) that the build counts.

Choices (docs/python-api.md repeats them):
- A reading is placed only inside the pose track, ends included. A reading inside a gap between
  two poses longer than ``max_gap`` (default 2x the nominal period, the median pose interval) is
  not placed: nobody knows how the robot moved there. A reading exactly at a pose is placed.
- Ranges: NaN is invalid; below the minimum range or -inf is too close (both unmapped); at or
  beyond the maximum range, or +inf (REP 117: no return), is a no-echo reading that the model maps
  as free space up to the maximum range without marking anything occupied.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dflog.errors import RecordingError
from dflog.world.se2 import wrap_angles

if TYPE_CHECKING:
    import polars as pl

    from dflog.recording.reader import Columns

# Reason codes, one per reading. ECHO and NO_ECHO are mapped; every other code is not.
ECHO, NO_ECHO, INVALID, TOO_CLOSE, BEFORE_TRACK, AFTER_TRACK, IN_GAP, UNKNOWN_FRAME = range(8)
REASONS: tuple[str, ...] = (
    "echo", "no_echo", "invalid", "too_close",
    "before_pose_track", "after_pose_track", "in_pose_gap", "unknown_frame",
)
MAPPED_CODES = (ECHO, NO_ECHO)
PLACED = ECHO  # a pose-track status: the track covers the time

DEFAULT_GAP_FACTOR = 2.0
# Ranges travel as float32: a reading of exactly the minimum or maximum range may come back a
# few ulp (6e-8 relative) on the wrong side of the float64 limit.
RANGE_LIMIT_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Placement:
    """Poses interpolated at a batch of times; ``status`` is PLACED where the track covers the
    time (the reading may still be refused for its range) or a track reason code."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    status: np.ndarray  # int8 reason code per time


class PoseTrack:
    """The robot pose over time, interpolated in SE(2).

    ``stamp_ns`` need not be sorted; duplicated stamps keep the last pose given for them (the
    latest correction of that instant). ``max_gap_ns=None`` uses ``DEFAULT_GAP_FACTOR`` times the
    nominal period.
    """

    def __init__(self, stamp_ns: np.ndarray, x: np.ndarray, y: np.ndarray, theta: np.ndarray,
                 max_gap_ns: int | None = None) -> None:
        stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
        values = np.column_stack([np.asarray(v, dtype=np.float64) for v in (x, y, theta)])
        finite = np.isfinite(values).all(axis=1)
        self.invalid_poses = int((~finite).sum())
        stamp_ns, values = stamp_ns[finite], values[finite]
        if stamp_ns.size == 0:
            raise RecordingError("pose track: no valid pose (every pose is missing or NaN); "
                                 "a recording needs poses on /pose to be mapped")
        order = np.argsort(stamp_ns, kind="stable")
        stamp_ns, values = stamp_ns[order], values[order]
        last_of_stamp = np.append(stamp_ns[1:] != stamp_ns[:-1], True)
        self.stamp_ns = stamp_ns[last_of_stamp]
        self.x, self.y, self.theta = values[last_of_stamp].T.copy()
        intervals = np.diff(self.stamp_ns)
        self.nominal_period_ns = int(np.median(intervals)) if intervals.size else 0
        if max_gap_ns is None:
            max_gap_ns = int(DEFAULT_GAP_FACTOR * self.nominal_period_ns)
        self.max_gap_ns = int(max_gap_ns)
        self.gaps = int((intervals > self.max_gap_ns).sum())

    @classmethod
    def from_frame(cls, poses: pl.DataFrame | Columns, max_gap_ns: int | None = None,
                   ) -> PoseTrack:
        """A track from ``Recording.poses()`` or its numpy columns (stamp_ns, x, y, theta)."""
        return cls(*(np.asarray(poses[name]) for name in ("stamp_ns", "x", "y", "theta")),
                   max_gap_ns)

    @property
    def start_ns(self) -> int:
        return int(self.stamp_ns[0])

    @property
    def end_ns(self) -> int:
        return int(self.stamp_ns[-1])

    def interpolate(self, t_ns: np.ndarray) -> Placement:
        """The robot pose at each time: linear in x, y and along the shorter arc in theta."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        stamps = self.stamp_ns
        status = np.full(t_ns.shape, PLACED, dtype=np.int8)
        status[t_ns < stamps[0]] = BEFORE_TRACK
        status[t_ns > stamps[-1]] = AFTER_TRACK
        if stamps.size == 1:
            shape = t_ns.shape
            return Placement(np.full(shape, self.x[0]), np.full(shape, self.y[0]),
                             np.full(shape, self.theta[0]), status)
        # Segment k spans stamps[k]..stamps[k+1]; the last stamp belongs to the last segment.
        k = np.clip(np.searchsorted(stamps, t_ns, side="right") - 1, 0, stamps.size - 2)
        span = stamps[k + 1] - stamps[k]
        offset = t_ns - stamps[k]
        fraction = np.clip(offset / span, 0.0, 1.0)
        at_pose = (offset == 0) | (offset == span)
        status[(span > self.max_gap_ns) & ~at_pose & (status == PLACED)] = IN_GAP
        x = self.x[k] + (self.x[k + 1] - self.x[k]) * fraction
        y = self.y[k] + (self.y[k + 1] - self.y[k]) * fraction
        turn = wrap_angles(self.theta[k + 1] - self.theta[k])
        theta = wrap_angles(self.theta[k] + turn * fraction)
        return Placement(x, y, theta, status)


def classify_ranges(ranges: np.ndarray, min_range: float | np.ndarray,
                    max_range: float | np.ndarray) -> np.ndarray:
    """Reason code of each range: ECHO, NO_ECHO (>= max range or +inf), INVALID (NaN) or
    TOO_CLOSE (< min range or -inf); the limits are widened by ``RANGE_LIMIT_TOLERANCE``."""
    ranges = np.asarray(ranges)
    slack = 1.0 - RANGE_LIMIT_TOLERANCE
    with np.errstate(invalid="ignore"):
        codes = np.where(ranges >= np.multiply(max_range, slack), NO_ECHO, ECHO).astype(np.int8)
        codes[ranges < np.multiply(min_range, slack)] = TOO_CLOSE
    codes[np.isnan(ranges)] = INVALID
    return codes


def scan_yaw_ramp(track: PoseTrack, start_ns: np.ndarray, duration_ns: np.ndarray,
                  ) -> tuple[Placement, np.ndarray]:
    """Pose of each scan at its middle beam's time, and the robot's turn from first to last beam.

    A beam i of B is measured at ``start + i * time_increment``; the robot turns meanwhile. The
    build maps a scan from the pose at mid-scan and adds ``turn * (i / (B - 1) - 0.5)`` to each
    beam's angle, which keeps the beams evenly spaced. The translation over half a scan (under
    5 mm at 0.5 m/s for the Hokuyo's 18.7 ms sweep) is below a cell and is ignored.

    A scan is placed only when its first, middle and last beam times are all placed; ``status``
    holds the first refusal reason otherwise.
    """
    start_ns = np.asarray(start_ns, dtype=np.int64)
    end_ns = start_ns + np.asarray(duration_ns, dtype=np.int64)
    middle = track.interpolate(start_ns + (end_ns - start_ns) // 2)
    first, last = track.interpolate(start_ns), track.interpolate(end_ns)
    status = middle.status.copy()
    for edge in (first.status, last.status):
        status = np.where(status == PLACED, edge, status).astype(np.int8)
    turn = wrap_angles(last.theta - first.theta)
    return Placement(middle.x, middle.y, middle.theta, status), turn
