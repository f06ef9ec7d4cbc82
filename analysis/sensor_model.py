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
  ``parse_no_return``).
- ``region_two``: ``murphy`` is eq. 4-5 as printed, under which a Region II cell near the cone's
  edge, |alpha| > beta (1 - r/R), gets P(s|E) < 0.5, i.e. *occupied* evidence from a reading
  that passed it; ``floor`` caps P(s|O) at 0.5 in Region II, so that space a reading passed
  through only ever gets free evidence.
- A NaN (or negative, or -inf) reading is invalid and touches nothing.

This module holds what a sensor model is (``SensorModel``: what it gives the kernels, the
literal oracle and the build), the models by name (``register_model``; a build picks them with
``sonar_model`` and ``laser_model``) and the two shipped ones with their parameters;
``analysis.kernels`` evaluates them cell by cell, folded into the Bayes update of eq. 8
(``analysis.lgm``), and ``analysis.literal`` writes them out one cell at a time.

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
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

from analysis.options import DEFAULT_LASER_MODEL, DEFAULT_SONAR_MODEL, REGION_TWO, SENSORS
from dflog.errors import ConfigError, DflogError

if TYPE_CHECKING:
    import numpy as np

    from analysis.lgm import LogOddsGrid
    from analysis.rebuild.config import BuildConfig
    from dflog.world.blueprint import GridFrame


# Region I half-widths of the sensors themselves (m): the MaxSonar's 1-inch steps and the
# echo's spread over a 0.1 m band; the Hokuyo UBG-04LX's +-1% of the range beyond 1 m (3 cm at
# a typical 3 m). The build never uses less than half a cell's diagonal (``region_one``).
SONAR_TOLERANCE_M = 0.1
LASER_TOLERANCE_M = 0.03


@dataclass(frozen=True)
class NoReturnPolicy:
    """What a reading with no echo does: clear (free evidence only) up to ``reach`` metres
    (inf: the sensor's maximum range, 0: touch nothing), for ``neighbours`` only when both
    neighbouring laser beams had no return either. Never occupied evidence."""

    reach: float
    neighbours: bool = False


def parse_no_return(text: str, key: str, laser: bool) -> NoReturnPolicy:
    """``ignore``, ``clear:D`` or (laser only) ``clear-if-neighbours:D``, D in metres or ``R``
    (the sensor's maximum range); ConfigError naming ``key`` otherwise."""
    kinds = ("clear", "clear-if-neighbours") if laser else ("clear",)
    expected = ("ignore, " + ", ".join(f"{k}:D" for k in kinds)
                + " (D in metres > 0, or R for the maximum range)")
    if text == "ignore":
        return NoReturnPolicy(0.0)
    kind, _, distance = str(text).partition(":")
    try:
        reach = math.inf if distance == "R" else float(distance)
    except ValueError:
        reach = math.nan
    if kind not in kinds or not (reach > 0):
        raise ConfigError(f"build config: {key} {text!r}, expected {expected}")
    return NoReturnPolicy(reach, kind == "clear-if-neighbours")


def region_one(tolerance: float | None, physical: float, resolution: float) -> float:
    """The Region I half-width (m) a build uses: ``tolerance`` when given, else the sensor's
    own value or half a cell's diagonal, whichever is larger: the cell holding the end point
    then always gets Region I, wherever in the cell the end point falls."""
    if tolerance is not None:
        return tolerance
    return max(physical, resolution * math.sqrt(0.5))


class Scan(NamedTuple):
    """A laser model's reading: the beams' angles (rad, sensor frame) and ranges (m)."""

    angles: np.ndarray
    ranges: np.ndarray


class SensorModel(Protocol):
    """What a sensor model gives the build, the live map and the tests.

    A sonar model's reading is one range (m); a laser model's is a ``Scan``. A NaN (or
    negative) range is invalid and touches nothing; a range at or beyond ``max_range`` is a no
    echo.
    """

    @property
    def max_range(self) -> float:
        """R (m): no cell farther than this from the sensor is touched (the live map gathers
        its window by it)."""

    @property
    def half_angle(self) -> float:
        """The half-angle (rad) of what one reading covers (a sonar's cone, a laser's beam), for
        the views and the observable faces."""

    def update(self, grid: LogOddsGrid, x: float, y: float, yaw: float, reading: Any) -> None:
        """Add one reading taken from sensor pose (x, y, yaw), grid frame, to ``grid`` (eq. 8
        in log-odds): through a compiled kernel or ``LogOddsGrid.add_likelihoods``."""

    def literal_update(self, prob: list[list[float]], frame: GridFrame, x: float, y: float,
                       yaw: float, reading: Any) -> None:
        """The same reading into a grid of probabilities one cell at a time, in plain Python:
        the oracle ``update`` is held to (``tests/test_model_registry.py`` runs every registered
        model against its own)."""

    def reach(self, ranges: np.ndarray) -> np.ndarray:
        """How far (m) each of these ranges maps (0 for an invalid one): what a build without a
        blueprint or extent makes its grid cover."""


@dataclass(frozen=True)
class SensorSetup:
    """What a build knows of one sensor when it makes its model: its frame, its maximum range
    (m: the rig's, else its readings'), a sonar's cone half-angle (rad: the rig's, else
    field_of_view / 2) and a laser's beam spacing (rad, of its scans)."""

    frame_id: str
    max_range: float
    half_angle: float | None = None
    angle_increment: float | None = None


@dataclass(frozen=True)
class ModelKind:
    """A sensor model by name: which sensor it maps (``SENSORS``), how a build makes it from its
    configuration and the sensor's setup, and a line for the docs."""

    name: str
    sensor: str
    make: Callable[[BuildConfig, SensorSetup], SensorModel]
    summary: str


MODELS: dict[tuple[str, str], ModelKind] = {}  # (sensor, name) -> kind


def register_model(kind: ModelKind) -> ModelKind:
    """Make a model available as ``BuildConfig.sonar_model`` / ``laser_model`` = its name."""
    if kind.sensor not in SENSORS:
        raise DflogError(f"sensor model {kind.name!r}: sensor {kind.sensor!r}, expected one of "
                         f"{', '.join(SENSORS)}")
    if (kind.sensor, kind.name) in MODELS:
        raise ValueError(f"sensor model {kind.name!r} of the {kind.sensor} is registered already")
    MODELS[(kind.sensor, kind.name)] = kind
    return kind


def model_names(sensor: str) -> tuple[str, ...]:
    """The registered models of ``sensor``, in the order they were registered."""
    return tuple(name for s, name in MODELS if s == sensor)


def model_kind(sensor: str, name: str) -> ModelKind:
    """The registered model ``name`` of ``sensor``; ConfigError naming the choices otherwise."""
    kind = MODELS.get((sensor, name))
    if kind is None:
        raise ConfigError(f"build config: {sensor}_model {name!r}, expected one of "
                          f"{', '.join(model_names(sensor))}")
    return kind


def _reach(ranges: np.ndarray, max_range: float, tolerance: float,
           no_echo_reach: float) -> np.ndarray:
    """An echo maps to s + tolerance, a no echo to its reach, both within R; invalid 0."""
    import numpy as np

    with np.errstate(invalid="ignore"):
        echo = np.minimum(ranges + tolerance, max_range)
        return np.where(ranges >= max_range, min(no_echo_reach, max_range),
                        np.where(ranges >= 0.0, echo, 0.0))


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

    @property
    def half_angle(self) -> float:
        """The cone's half-angle beta (rad)."""
        return self.beta

    @cached_property
    def kernel_parameters(self) -> np.ndarray:
        """(beta, R, tolerance, max_occupied, epsilon, no_echo_reach, floor) as the cone kernel
        takes them (``analysis.kernels.cone_update``), made once a model."""
        import numpy as np

        return np.array([self.beta, self.max_range, self.tolerance, self.max_occupied,
                         self.epsilon, float(self.no_echo_reach),
                         1.0 if self.region_two == "floor" else 0.0])

    def update(self, grid: LogOddsGrid, x: float, y: float, yaw: float, reading: float) -> None:
        """One range (m) through the compiled cone kernel (``LogOddsGrid.update_cone``)."""
        grid.update_cone(x, y, yaw, reading, self)

    def literal_update(self, prob: list[list[float]], frame: GridFrame, x: float, y: float,
                       yaw: float, reading: float) -> None:
        """``analysis.literal.literal_cone_update``."""
        from analysis.literal import literal_cone_update  # numpy: not for the config's checks

        literal_cone_update(prob, frame, x, y, yaw, reading, self)

    def reach(self, ranges: np.ndarray) -> np.ndarray:
        """s + tolerance for an echo, ``no_echo_reach`` for a no echo, within R."""
        return _reach(ranges, self.max_range, self.tolerance, self.no_echo_reach)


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

    @property
    def half_angle(self) -> float:
        """The beam's half-angle (rad)."""
        return self.beam_half_angle

    def update(self, grid: LogOddsGrid, x: float, y: float, yaw: float, reading: Scan) -> None:
        """One scan through the compiled beam kernels (``LogOddsGrid.update_scan``)."""
        grid.update_scan(x, y, yaw, reading.angles, reading.ranges, self)

    def literal_update(self, prob: list[list[float]], frame: GridFrame, x: float, y: float,
                       yaw: float, reading: Scan) -> None:
        """``analysis.literal.literal_scan_update``."""
        from analysis.literal import literal_scan_update  # numpy: not for the config's checks

        literal_scan_update(prob, frame, x, y, yaw, list(map(float, reading.angles)),
                            list(map(float, reading.ranges)), self)

    def reach(self, ranges: np.ndarray) -> np.ndarray:
        """s + tolerance for a return, ``no_return_reach`` for a beam without one, within R."""
        return _reach(ranges, self.max_range, self.tolerance, self.no_return_reach)

    @classmethod
    def for_scan(cls, angle_increment: float, max_range: float, tolerance: float,
                 group: int = 1, max_occupied: float = 0.98,
                 epsilon: float = 1e-3, on_axis: bool = True, **policy: Any) -> LaserModel:
        """The model whose beams tile the scan: half-angle = half the spacing of the kept beams;
        ``policy``: the no-return and axis fields."""
        return cls(abs(angle_increment) * group / 2.0, max_range, tolerance, max_occupied, group,
                   epsilon, on_axis, **policy)



def cone_from_config(config: BuildConfig, setup: SensorSetup) -> ConeModel:
    """Murphy's cone of a sonar as a build configures it: beta from ``sonar_beam_half_angle``
    or the setup, Region I from ``sonar_tolerance`` (``region_one``), ``sonar_no_echo``,
    ``sonar_region_two`` and eq. 2's ``max_occupied``."""
    beta = config.sonar_beam_half_angle or setup.half_angle
    if beta is None:
        raise ConfigError(f"sonar frame {setup.frame_id!r}: no cone half-angle (expected the "
                          "rig's or the readings' field of view)")
    return ConeModel(float(beta), setup.max_range,
                     region_one(config.sonar_tolerance, SONAR_TOLERANCE_M, config.resolution),
                     config.max_occupied,
                     no_echo_reach=parse_no_return(config.sonar_no_echo, "sonar_no_echo",
                                                   laser=False).reach,
                     region_two=config.sonar_region_two)


def beam_from_config(config: BuildConfig, setup: SensorSetup) -> LaserModel:
    """The cone per laser beam as a build configures it: the beams of the scan's spacing
    (``laser_group``, ``laser_beam_half_angle``), Region I from ``laser_tolerance``, the
    ``laser_no_return`` policy, the ``laser_footprint`` and ``laser_on_axis``."""
    policy = parse_no_return(config.laser_no_return, "laser_no_return", laser=True)
    tolerance = region_one(config.laser_tolerance, LASER_TOLERANCE_M, config.resolution)
    extras: dict[str, Any] = {
        "on_axis": config.laser_on_axis, "no_return_reach": policy.reach,
        "no_return_neighbours": policy.neighbours,
        "axis_halfwidth": (config.resolution / 2.0 if config.laser_footprint == "axis"
                           else math.inf)}
    if config.laser_beam_half_angle is None:
        if setup.angle_increment is None:
            raise ConfigError(f"laser frame {setup.frame_id!r}: no beam spacing")
        return LaserModel.for_scan(setup.angle_increment, setup.max_range, tolerance,
                                   config.laser_group, config.max_occupied, **extras)
    return LaserModel(config.laser_beam_half_angle, setup.max_range, tolerance,
                      config.max_occupied, config.laser_group, **extras)


register_model(ModelKind(DEFAULT_SONAR_MODEL, "sonar", cone_from_config,
                         "Murphy's cone, eq. 2-5 (ConeModel)"))
register_model(ModelKind(DEFAULT_LASER_MODEL, "laser", beam_from_config,
                         "Murphy's cone per beam, its cells scored as elements of the optic axis "
                         "(LaserModel)"))
