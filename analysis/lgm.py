"""Local grid maps (LGMs): the recursive Bayes update of eq. 8, held in log-odds.

Eq. 8 with the prior P_old of a cell and the likelihood P(s|O) of a reading, P(s|E) = 1 - P(s|O),

    P_new = P(s|O) P_old / [P(s|O) P_old + (1 - P(s|O)) (1 - P_old)],

is exactly a sum in log-odds, logit(P_new) = logit(P(s|O)) + logit(P_old), with the prior 0.5
(log-odds 0) for a cell never observed. Log-odds are fast and do not saturate at 1.0 in floating
point. Eq. 9 is redundant (P(e|s) = 1 - P(o|s)).

Which cells a reading touches, and the likelihood each gets, are in ``analysis.kernels``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from analysis.kernel_loader import AXIS_COST_PER_WINDOW_CELL, kernels
from dflog.errors import DflogError

if TYPE_CHECKING:
    from analysis.sensor_model import ConeModel, LaserModel, SensorModel
    from dflog.world.blueprint import GridFrame


def logit(p: float) -> float:
    """log(p / (1 - p))."""
    return math.log(p / (1.0 - p))


def probability(logodds: np.ndarray) -> np.ndarray:
    """P(occupied) of log-odds, element-wise (the inverse of ``logit``)."""
    # The logistic function as scipy.special.expit computes it, bit for bit, without loading
    # scipy.special for it; exp overflows to inf for log-odds below -709, and 1 / inf is the 0
    # expit gives there.
    with np.errstate(over="ignore"):
        return 1.0 / (1.0 + np.exp(-logodds))


def _check_pose(x: float, y: float, yaw: float) -> None:
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
        raise DflogError(f"sensor pose (x, y, yaw) = ({x}, {y}, {yaw}): expected finite numbers")


class LogOddsGrid:
    """One sensor's LGM on ``frame``: log-odds of occupancy per cell and how often each cell was
    touched.

    ``clamp`` = (p_min, p_max), probabilities, bounds the log-odds after every update the way
    OctoMap does (its defaults are (0.1192, 0.971)); ``None`` (the paper's reading, the default)
    leaves them unbounded.
    """

    def __init__(self, frame: GridFrame, clamp: tuple[float, float] | None = None) -> None:
        if frame.width < 1 or frame.height < 1 or not frame.resolution > 0.0:
            raise DflogError(f"grid frame {frame}: expected width, height >= 1 and resolution > 0")
        if clamp is not None and not 0.0 < clamp[0] < 0.5 < clamp[1] < 1.0:
            raise DflogError(f"LGM clamp {clamp!r}: expected (p_min, p_max), 0 < p_min < 0.5 < "
                             "p_max < 1")
        self.clamp = clamp
        self._clamp_logodds = (-math.inf, math.inf) if clamp is None else (logit(clamp[0]),
                                                                             logit(clamp[1]))
        self.frame = frame
        self.logodds = np.zeros((frame.height, frame.width), np.float64)
        self.updates = np.zeros((frame.height, frame.width), np.int32)
        # Buffers of the beam-axis scan kernel, made on its first scan and grown when a scan
        # needs more: no scan allocates its cell arrays (``kernels.axis_scan_update``).
        self._mark: np.ndarray | None = None
        self._stamp = 0
        self._fbuf = np.empty((5, 0))
        self._ibuf = np.empty((2, 0), np.int64)
        self._need = np.zeros(1, np.int64)
        # window cells one axis cell costs; 0 always walks the axes, inf never (tests)
        self.axis_cost = AXIS_COST_PER_WINDOW_CELL

    @property
    def frame(self) -> GridFrame:
        """Where the cells lie; a live map's window moves it from reading to reading."""
        return self._frame

    @frame.setter
    def frame(self, frame: GridFrame) -> None:
        self._frame = frame
        # the cone kernel's grid parameters, made once a frame rather than once a reading
        self._cone_grid = np.array([frame.origin_x, frame.origin_y, frame.resolution,
                                    *self._clamp_logodds])

    def add_reading(self, model: SensorModel, x: float, y: float, yaw: float,
                    reading: Any) -> None:
        """Add one reading of ``model``'s sensor from sensor pose (x, y, yaw), map frame."""
        model.update(self, x, y, yaw, reading)

    def add_likelihoods(self, rows: np.ndarray, cols: np.ndarray,
                        p_occupied: np.ndarray) -> None:
        """Eq. 8 for one reading's cells, distinct (row, col) pairs, each with its likelihood
        P(s|O) in (0, 1): log-odds added, then clamped; for models written with numpy."""
        rows, cols = np.asarray(rows, np.intp), np.asarray(cols, np.intp)
        p = np.asarray(p_occupied, np.float64)
        shape = self.logodds.shape
        if not (rows.shape == cols.shape == p.shape and rows.ndim == 1):
            raise DflogError(f"likelihoods: {rows.shape} rows, {cols.shape} columns and "
                             f"{p.shape} likelihoods, expected three 1-D arrays of one length")
        if rows.size and not (rows.min() >= 0 and rows.max() < shape[0] and cols.min() >= 0
                              and cols.max() < shape[1]):
            raise DflogError(f"likelihoods: cells outside the {shape[0]} x {shape[1]} grid")
        if not np.all((p > 0.0) & (p < 1.0)):
            raise DflogError("likelihoods: expected every P(s|O) in (0, 1)")
        flat = rows * shape[1] + cols
        if np.unique(flat).size != flat.size:
            raise DflogError("likelihoods: a cell given twice, expected distinct cells")
        low, high = self._clamp_logodds
        cells = self.logodds.reshape(-1)
        cells[flat] = np.clip(cells[flat] + np.log(p / (1.0 - p)), low, high)
        self.updates.reshape(-1)[flat] += 1

    def update_cone(self, x: float, y: float, yaw: float, range_m: float,
                    model: ConeModel) -> None:
        """Add one sonar reading from sensor pose (x, y, yaw), map frame (eq. 2-5, 8)."""
        # float(): one compiled signature whatever the caller passes (a float32 would be
        # another, with other roundings); the kernel checks the pose itself (-1)
        if kernels.cone_update(self.logodds, self.updates, self._cone_grid, float(x), float(y),
                               float(yaw), float(range_m), model.kernel_parameters) < 0:
            _check_pose(x, y, yaw)

    def update_scan(self, x: float, y: float, yaw: float, angles: np.ndarray,
                    ranges: np.ndarray, model: LaserModel) -> None:
        """Add one laser scan taken from sensor pose (x, y, yaw) in the map frame: the cone model
        per beam (eq. 2-5, ``LaserModel``) and eq. 8.

        ``angles`` (rad, sensor frame, within [-pi, pi], in any order) and ``ranges`` (m) per
        beam; NaN (or -inf) beams update nothing, +inf is a beam with no return. After grouping
        (``model.group``), every cell gets the update of its nearest kept beam; the model's
        no-return policy and axis half-width apply. Beams either side of the +-pi seam are not
        neighbours: a full-turn scanner leaves a sliver there.
        """
        _check_pose(x, y, yaw)
        angles = np.asarray(angles, np.float64)
        ranges = np.asarray(ranges, np.float64)
        if angles.ndim != 1 or angles.shape != ranges.shape:
            raise DflogError(f"laser scan: {angles.shape} angles for {ranges.shape} ranges, "
                             "expected two 1-D arrays of the same length")
        if model.group > 1:
            angles, ranges = angles[::model.group], ranges[::model.group]
        angles, ranges = np.ascontiguousarray(angles), np.ascontiguousarray(ranges)
        f = self.frame
        args = (f.origin_x, f.origin_y, f.resolution, float(x), float(y), float(yaw), angles,
                ranges, model.beam_half_angle, model.max_range, model.tolerance,
                model.max_occupied, model.epsilon, *self._clamp_logodds, model.on_axis,
                float(model.no_return_reach), model.no_return_neighbours,
                float(model.axis_halfwidth))
        status = self._scan(args, math.isfinite(model.axis_halfwidth))
        if status == -1:  # not ascending
            order = np.argsort(angles, kind="stable")
            if not np.all(np.diff(angles[order]) > 0.0):
                raise DflogError("laser scan: repeated or NaN beam angles, expected distinct "
                                 "angles")
            args = (*args[:6], angles[order], ranges[order], *args[8:])
            status = self._scan(args, math.isfinite(model.axis_halfwidth))
        if status == -2:
            raise DflogError(f"laser scan: beam angles from {angles.min():.6g} to "
                             f"{angles.max():.6g} rad, expected within [-pi, pi]")

    def _scan(self, args: tuple, on_axes: bool) -> int:
        """One scan through the window kernel, or the beam-axis kernel in this grid's buffers."""
        if not on_axes:
            return kernels.scan_update(self.logodds, self.updates, *args)
        if self._mark is None:
            self._mark = np.zeros(self.logodds.shape, np.int64)
        self._stamp += 1
        while True:
            status = kernels.axis_scan_update(self.logodds, self.updates, self._mark,
                                              self._stamp, self._fbuf, self._ibuf, self._need,
                                              *args, self.axis_cost)
            if status != -3:
                return status
            size = int(self._need[0]) * 2
            self._fbuf, self._ibuf = np.empty((5, size)), np.empty((2, size), np.int64)

    def probability(self) -> np.ndarray:
        """P(occupied) per cell, float64 [H, W]; 0.5 where never updated."""
        return probability(self.logodds)

    def known(self) -> np.ndarray:
        """Cells touched by at least one reading, bool [H, W]."""
        return self.updates > 0
