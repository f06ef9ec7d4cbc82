"""Murphy's cone sensor model (paper eq. 2-5; Murphy, *Introduction to AI Robotics*, eq. 11.1-2).

The equations give *likelihoods* of a reading s given a cell's state, P(s|Occupied) and
P(s|Empty) = 1 - P(s|Occupied), for a cell at distance r from the sensor and angle alpha from its
axis. A reading touches the cells inside the cone, |alpha| <= beta and r <= min(s + tolerance, R):

- Region I, the arc at the reading, |r - s| <= tolerance (eq. 2, 3):
  P(s|O) = ((R - r)/R + (beta - |alpha|)/beta) / 2 * max_occupied.
- Region II, between the sensor and the reading, r < s - tolerance (eq. 4, 5):
  P(s|E) = ((R - r)/R + (beta - |alpha|)/beta) / 2, P(s|O) = 1 - P(s|E).
- A reading at or beyond R is a *no echo*. The paper says nothing of it; it never adds occupied
  evidence: it clears its cone (the laser: its beam) up to ``no_echo_reach`` with free evidence
  only, P(s|O) = min(1 - belief, 0.5), and 0 touches nothing (the named policies of
  ``analysis.rebuild.config.parse_no_return``).
- ``region_two``: ``murphy`` is eq. 4-5 as printed, under which a Region II cell near the cone's
  edge, |alpha| > beta (1 - r/R), gets P(s|E) < 0.5, i.e. *occupied* evidence from a reading
  that passed it; ``floor`` caps P(s|O) at 0.5 in Region II, so that space a reading passed
  through only ever gets free evidence.
- A NaN (or negative, or -inf) reading is invalid and touches nothing.

This module holds the models' parameters; ``analysis.kernels`` evaluates the model cell by cell,
folded into the Bayes update of eq. 8 (``analysis.lgm``).

Likelihoods are clamped to [epsilon, 1 - epsilon]: the model reaches exactly 0 (Region I at r = R
or |alpha| = beta) and exactly 1 (Region II at r = 0 on the axis), and a likelihood of 0 or 1 is an
infinite log-odds under eq. 8, which would freeze the cell forever whatever later readings say.

The laser uses "a similar relation ... where the elements of the optic axis are considered"
(``LaserModel``): per beam, the cells of a narrow cone around its optic axis, each scored as an
element *of the axis*, i.e. with the angular term (beta - |alpha|)/beta of a cell on the axis, 1
(``on_axis=True``, the default). The narrow cone only decides which cells belong to the beam.
``on_axis=False`` scores them with their own |alpha| as the sonar cone does. That literal reading
ruins a laser map: a Region II cell has P(s|E) < 0.5, evidence of *occupancy*, whenever
|alpha| > beta (1 - r/R), and as each cell sits at the same place within its nearest beam's cone
scan after scan, free space is driven to a salt-and-pepper of 0 and 1 (measured on environment
#1: laser LGM MATCH -3.71 bits/cell literal, +0.47 on the axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from analysis.options import REGION_TWO
from dflog.errors import DflogError


def _check(name: str, beta: float, max_range: float, tolerance: float, max_occupied: float,
           epsilon: float) -> None:
    if not 0.0 < beta < math.pi / 2:
        raise DflogError(f"{name}: half-angle {beta!r} rad, expected 0 < beta < pi/2")
    if not (max_range > 0.0 and math.isfinite(max_range)):
        raise DflogError(f"{name}: max_range {max_range!r} m, expected a positive finite range")
    if not (tolerance >= 0.0 and math.isfinite(tolerance)):
        raise DflogError(f"{name}: tolerance {tolerance!r} m, expected >= 0")
    if not 0.0 < max_occupied <= 1.0:
        raise DflogError(f"{name}: max_occupied {max_occupied!r}, expected in (0, 1]")
    if not 0.0 < epsilon < 0.5:
        raise DflogError(f"{name}: epsilon {epsilon!r}, expected in (0, 0.5)")




def _check_reach(name: str, reach: float) -> None:
    if not reach >= 0.0:
        raise DflogError(f"{name}: no-echo reach {reach!r} m, expected >= 0 (inf: up to R)")


@dataclass(frozen=True)
class ConeModel:
    """Murphy's sonar cone: half-angle ``beta`` (rad), maximum range R and Region I half-width
    ``tolerance`` (m); a no echo clears up to ``no_echo_reach`` (m, free evidence only);
    ``region_two`` is one of ``REGION_TWO``."""

    beta: float
    max_range: float
    tolerance: float
    max_occupied: float = 0.98
    epsilon: float = 1e-3
    no_echo_reach: float = math.inf
    region_two: str = "murphy"

    def __post_init__(self) -> None:
        _check("sonar cone model", self.beta, self.max_range, self.tolerance, self.max_occupied,
               self.epsilon)
        _check_reach("sonar cone model", self.no_echo_reach)
        if self.region_two not in REGION_TWO:
            raise DflogError(f"sonar cone model: region_two {self.region_two!r}, expected one "
                             f"of {', '.join(REGION_TWO)}")


@dataclass(frozen=True)
class LaserModel:
    """The cone model applied per laser beam, with a narrow cone of half-angle
    ``beam_half_angle`` (rad, of the order of half the beam spacing times ``group``).

    ``group`` is the beam grouping of the paper's footnote 1: the scan is cut into consecutive
    groups of ``group`` beams and each group is represented by its first beam (decimation).
    """

    beam_half_angle: float
    max_range: float
    tolerance: float
    max_occupied: float = 0.98
    group: int = 1
    epsilon: float = 1e-3
    on_axis: bool = True  # angular term of a cell on the optic axis (see the module docstring)
    no_return_reach: float = math.inf  # a beam with no return clears up to here (free only)
    no_return_neighbours: bool = False  # ... and only when both neighbours had no return
    axis_halfwidth: float = math.inf  # m: cells farther from the beam's axis are not touched

    def __post_init__(self) -> None:
        _check("laser beam model", self.beam_half_angle, self.max_range, self.tolerance,
               self.max_occupied, self.epsilon)
        _check_reach("laser beam model", self.no_return_reach)
        if not self.axis_halfwidth > 0.0:
            raise DflogError(f"laser beam model: axis_halfwidth {self.axis_halfwidth!r} m, "
                             "expected > 0 (inf: the whole wedge)")
        if not (isinstance(self.group, int) and self.group >= 1):
            raise DflogError(f"laser beam model: group {self.group!r}, expected an integer >= 1")

    @classmethod
    def for_scan(cls, angle_increment: float, max_range: float, tolerance: float,
                 group: int = 1, max_occupied: float = 0.98,
                 epsilon: float = 1e-3, on_axis: bool = True, **policy: Any) -> LaserModel:
        """The model whose beams tile the scan: half-angle = half the spacing of the kept beams;
        ``policy``: the no-return and axis fields."""
        return cls(abs(angle_increment) * group / 2.0, max_range, tolerance, max_occupied, group,
                   epsilon, on_axis, **policy)

