"""The reading feeds of a build: sonar readings and laser scans placed by the pose track (SE(2)
pose at the header stamp composed with the mount), classified (``analysis.sync.REASONS``) and
handed out as (stamp, update) pairs, each update one recursive Bayes step (eq. 8) of Murphy's
model (eq. 2-5) on an LGM.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from functools import partial

import numpy as np

from analysis.lgm import LogOddsGrid
from analysis.rebuild.plan import BuildPlan, Sensor
from analysis.sensor_model import Scan
from analysis.sync import (
    INVALID,
    MAPPED_CODES,
    NO_ECHO,
    PLACED,
    REASONS,
    TOO_CLOSE,
    UNKNOWN_FRAME,
    classify_ranges,
    scan_yaw_ramp,
)
from dflog.recording.reader import LaserScans
from dflog.world.se2 import compose_arrays, wrap_angles

Update = Callable[[], None]


class PoseCap:
    """``readings_per_pose``: at most ``cap`` readings of a sensor are mapped while the robot
    stays at one pose (the same x, y, theta as that sensor's previous mapped reading); ``capped``
    counts the readings left out."""

    def __init__(self, cap: int | None) -> None:
        self.cap, self.capped = cap, 0
        self._last: dict[int, tuple[float, float, float]] = {}
        self._count: dict[int, int] = {}

    def admit(self, sensor: int, pose: tuple[float, float, float]) -> bool:
        """Whether the next reading of ``sensor`` at ``pose`` is mapped."""
        if self.cap is None:
            return True
        count = self._count.get(sensor, 0) + 1 if self._last.get(sensor) == pose else 1
        if count > self.cap:
            self.capped += 1
            return False
        self._last[sensor], self._count[sensor] = pose, count
        return True


class SonarFeed:
    """The sonar readings, placed all at once (the table is small), handed out in stamp order;
    ``counts`` (reason -> readings) is filled on construction."""

    def __init__(self, plan: BuildPlan, lgm: LogOddsGrid, counts: dict[str, int]) -> None:
        table, sonars = plan.sonar_table, plan.sonars
        self.lgm, self.next_row = lgm, 0
        self.stamp_ns = table["stamp_ns"]
        self.range_m = table["range_m"].astype(np.float64)
        self.frames, self.which = np.unique(table["frame_id"].astype(str),
                                            return_inverse=True)
        frames = self.frames
        unmounted = Sensor(0.0, 0.0, 0.0, math.nan, math.nan, None)
        self.sensors = [sonars.get(f, unmounted) for f in frames]
        per_row = {key: np.array([getattr(s, key) for s in self.sensors])[self.which]
                   for key in ("mount_x", "mount_y", "mount_yaw", "min_range", "max_range")}
        placed = plan.track.interpolate(self.stamp_ns)
        self.x, self.y, self.yaw = compose_arrays(placed.x, placed.y, placed.theta,
                                                 per_row["mount_x"], per_row["mount_y"],
                                                 per_row["mount_yaw"])
        codes = placed.status.copy()
        mounted = np.array([f in sonars for f in frames])[self.which]
        codes[(codes == PLACED) & ~mounted] = UNKNOWN_FRAME
        by_range = classify_ranges(self.range_m, per_row["min_range"], per_row["max_range"])
        # The model decides no-echo on the float64 limit; send +inf so that it agrees.
        self.range_m[by_range == NO_ECHO] = np.inf
        codes = np.where(codes == PLACED, by_range, codes)
        tally = np.bincount(codes, minlength=len(REASONS))
        counts.update(zip(REASONS, map(int, tally), strict=True))
        self.mapped = np.isin(codes, MAPPED_CODES)
        # each row's update arguments as Python floats: a numpy scalar costs the update a
        # conversion, and the per-row indexing of four arrays costs more than the list's
        self._arguments = list(zip(self.x.tolist(), self.y.tolist(), self.yaw.tolist(),
                                   self.range_m.tolist(), strict=True))
        self.cap = PoseCap(plan.config.readings_per_pose)
        if self.cap.cap is not None:
            for row in np.flatnonzero(self.mapped):
                pose = (float(placed.x[row]), float(placed.y[row]), float(placed.theta[row]))
                self.mapped[row] = self.cap.admit(int(self.which[row]), pose)

    def until(self, stop: int) -> Iterator[tuple[int, Callable[[], None]]]:
        """The mapped readings of the rows before ``stop`` not handed out yet."""
        while self.next_row < stop:
            row = self.next_row
            self.next_row += 1
            if self.mapped[row]:
                yield int(self.stamp_ns[row]), partial(
                    self.lgm.add_reading, self.sensors[self.which[row]].model,
                    *self._arguments[row])


class LaserFeed:
    """One batch of laser scans at a time: placed, deskewed and classified beam by beam;
    ``scan_counts`` and ``beam_counts`` (reason -> count) grow with every batch."""

    def __init__(self, plan: BuildPlan, lgm: LogOddsGrid, scan_counts: dict[str, int],
                 beam_counts: dict[str, int]) -> None:
        self.plan, self.track, self.lgm = plan, plan.track, lgm
        self.deskew = plan.config.laser_deskew
        self.scan_counts, self.beam_counts = scan_counts, beam_counts
        self._sensors: dict[tuple[str, float, float, float], Sensor | None] = {}
        self.cap = PoseCap(plan.config.readings_per_pose)

    def _sensor(self, scans: LaserScans) -> Sensor | None:
        """The laser of this batch's layout (the reader starts a new batch when it changes)."""
        layout = (scans.frame_id, scans.angle_increment, scans.range_min, scans.range_max)
        if layout not in self._sensors:
            self._sensors[layout] = self.plan.laser_for(scans)
        return self._sensors[layout]

    def load(self, scans: LaserScans) -> np.ndarray:
        """Place and classify a batch; returns its scan indices in stamp order."""
        n, beams = scans.ranges.shape
        self.sensor = s = self._sensor(scans)
        increment = scans.time_increment if math.isfinite(scans.time_increment) else 0.0
        sweep_ns = np.full(n, round((beams - 1) * max(increment, 0.0) * 1e9), np.int64)
        placed, turn = scan_yaw_ramp(self.track, scans.stamp_ns, sweep_ns)
        status = placed.status if s is not None else np.full(n, UNKNOWN_FRAME)
        self.placed = status == PLACED
        refused = np.bincount(status[~self.placed], minlength=len(REASONS))
        if self.cap.cap is not None:  # a scan beyond the cap is placed but not mapped
            for j in np.argsort(scans.stamp_ns, kind="stable"):
                if self.placed[j]:
                    self.placed[j] = self.cap.admit(0, (float(placed.x[j]), float(placed.y[j]),
                                                        float(placed.theta[j])))
        for code in np.flatnonzero(refused):
            self.scan_counts[REASONS[code]] += int(refused[code])
            self.beam_counts[REASONS[code]] += int(refused[code]) * beams
        self.scan_counts["mapped"] += int(self.placed.sum())
        order = np.argsort(scans.stamp_ns, kind="stable")
        if not self.placed.any():
            return order
        self.rows = np.cumsum(self.placed) - 1  # scan index -> row among the placed scans
        self.ranges = scans.ranges[self.placed].astype(np.float64)
        codes = classify_ranges(self.ranges, s.min_range, s.max_range)
        for code, total in enumerate(np.bincount(codes.ravel(), minlength=len(REASONS))):
            self.beam_counts[REASONS[code]] += int(total)
        # The model maps every non-negative range: refused beams must touch nothing, and
        # no-echo beams are sent as +inf so that the model's own float64 test agrees.
        self.ranges[(codes == INVALID) | (codes == TOO_CLOSE)] = np.nan
        self.ranges[codes == NO_ECHO] = np.inf
        self.x, self.y, self.yaw = compose_arrays(placed.x, placed.y, placed.theta, s.mount_x,
                                                 s.mount_y, s.mount_yaw)
        # Deskew: beam i of B is measured (i / (B - 1) - 1/2) of a sweep after mid-sweep, when
        # the robot has turned that share of the sweep's turn.
        ramp = np.linspace(-0.5, 0.5, beams) if self.deskew else np.zeros(beams)
        angles = scans.angles()[None, :] + turn[self.placed][:, None] * ramp[None, :]
        self.angles = wrap_angles(angles) if np.abs(angles).max() > np.pi else angles
        return order

    def updater(self, j: int) -> Callable[[], None]:
        """The update of placed scan ``j``, from the mid-sweep sensor pose."""
        row = self.rows[j]
        return partial(self.lgm.add_reading, self.sensor.model, self.x[j], self.y[j],
                       self.yaw[j], Scan(self.angles[row], self.ranges[row]))
