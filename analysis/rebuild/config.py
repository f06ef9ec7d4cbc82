"""What a build is asked to do: ``BuildConfig`` and its validation."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from analysis.options import (
    BASELINES,
    DEFAULT_FUSION,
    DEFAULT_PRESET,
    FUSION_RULES,
    LASER_TRUST,
    REGION_TWO,
    SONAR_TRUST,
    ConventionalParams,
)
from dflog.errors import ConfigError, DflogError

if TYPE_CHECKING:
    from analysis.filters import FilterPreset

GRID_NAMES = ("sonar", "laser", "conventional", "df_sonar", "df_laser", "fused")
SNAPSHOT_MODES = ("station", "end", "reading")
# The paper's own framing, through the same pipeline as the DF; with the same fusion it is also
# the stronger of the two on F1 in the paired study (docs/study.md), so the DF is not measured
# against a weak baseline.
DEFAULT_BASELINE = "common-threshold"
# Both baselines, whatever ``conventional_baseline`` says, for the reports that show them side by
# side (dflog metrics, dflog study): grid name -> baseline.
BASELINE_GRIDS = {"common_threshold": "common-threshold", "laser_confirmed": "laser-confirmed"}
REPORT_GRIDS = (*GRID_NAMES, *BASELINE_GRIDS)
LASER_FOOTPRINTS = ("axis", "wedge")
# Region I half-widths of the sensors themselves (m): the MaxSonar's 1-inch steps and the
# echo's spread over a 0.1 m band; the Hokuyo UBG-04LX's +-1% of the range beyond 1 m (3 cm at
# a typical 3 m). The build never uses less than half a cell's diagonal (``region_one``).
SONAR_TOLERANCE_M = 0.1
LASER_TOLERANCE_M = 0.03
# The grid covers the mapped end points with this many cells to spare (``extent`` rule).
EXTENT_MARGIN_CELLS = 2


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


@dataclass(frozen=True)
class BuildConfig:
    """How to rebuild the maps.

    - ``resolution``: cell size (m). The grid frame is the blueprint's (resampled to this cell
      size) when the recording has one, else the bounding box of the poses and of the end points
      of every mapped reading (``EXTENT_MARGIN_CELLS`` to spare, origin on the resolution);
      ``extent`` = (x_min, y_min, x_max, y_max) in metres overrides both.
    - ``filter_preset``: dedicated filter preset name or .toml path (eq. 10, 11).
    - ``fusion``: how the filtered LGMs are fused, one of ``analysis.fusion.FUSION_RULES``.
    - ``conventional``: parameters of the reconstructed thresholding baseline (eq. 1).
    - ``sonar_tolerance``, ``laser_tolerance``: Region I half-width (m) of eq. 2-5; None = the
      sensor's own (``SONAR_TOLERANCE_M``, ``LASER_TOLERANCE_M``) or half a cell's diagonal,
      whichever is larger (``region_one``).
    - ``sonar_no_echo``, ``laser_no_return``: what a reading without an echo does
      (``parse_no_return``): ``ignore`` (the default for both, chosen in docs/real-data.md),
      ``clear:D``, for the laser also ``clear-if-neighbours:D``. Never occupied evidence.
    - ``sonar_region_two``: ``floor`` (default: a reading never gives occupied evidence to the
      space it passed through) or ``murphy`` (eq. 4-5 as printed), see analysis.sensor_model.
    - ``sonar_beam_half_angle`` (rad): overrides the rig's cone half-angle beta, None = the
      rig's (or the readings' field_of_view / 2).
    - ``laser_footprint``: ``axis`` (default: a beam touches the cells whose centre lies within
      half a cell of its optic axis, the cells the axis crosses) or ``wedge`` (every cell nearer
      that beam than any other, up to half the beam spacing either side).
    - ``readings_per_pose``: at most this many readings per sensor are mapped while the robot
      stands at one pose (None: all); the paper has one observation per sensor per position.
    - ``laser_group``: beam decimation of the paper's footnote 1; ``laser_beam_half_angle``
      (rad): the beam cone, None = half the spacing of the kept beams; ``laser_on_axis``:
      score the laser's cells as elements of the optic axis (True, see analysis.sensor_model)
      or with their own angle from the beam (False, the literal cone).
    - ``max_occupied``: eq. 2's ceiling (0.98, the paper).
    - ``clamp``: (p_min, p_max) log-odds clamp of the LGMs, None = unclamped (the paper).
    - ``snapshot``: "station" (at the end of each stop-and-go station, and at the end), "end",
      a period in seconds of recording time, or "reading" (after every mapped reading).
    - ``max_pose_gap``: longest pose interval (s) a reading may be interpolated across, None =
      twice the nominal pose period.
    - ``laser_deskew``: correct each beam for the robot's turn during the sweep.
    - ``pose_topic``: the poses to map with, None = the rig's odometry topic, else /pose (the
      simulator's ground truth /pose/truth separates sensor-model error from odometry error).
    - ``conventional_baseline``: which reconstruction of eq. 1 the ``conventional`` grid holds,
      one of ``analysis.conventional.BASELINES`` (both are reported as ``REPORT_GRIDS``).
    - ``sonar_trust``, ``laser_trust``: (low, high) likelihood bounds of each sensor in the
      ``bayes-trust`` fusion.
    """

    resolution: float = 0.05
    filter_preset: str = DEFAULT_PRESET
    fusion: str = DEFAULT_FUSION
    conventional: ConventionalParams = field(default_factory=ConventionalParams)
    sonar_tolerance: float | None = None
    laser_tolerance: float | None = None
    sonar_no_echo: str = "ignore"
    laser_no_return: str = "ignore"
    sonar_region_two: str = "floor"
    sonar_beam_half_angle: float | None = None
    laser_footprint: str = "axis"
    readings_per_pose: int | None = None
    laser_group: int = 1
    laser_beam_half_angle: float | None = None
    laser_on_axis: bool = True
    max_occupied: float = 0.98
    clamp: tuple[float, float] | None = None
    snapshot: str | float = "station"
    extent: tuple[float, float, float, float] | None = None
    max_pose_gap: float | None = None
    laser_deskew: bool = True
    pose_topic: str | None = None
    conventional_baseline: str = DEFAULT_BASELINE
    sonar_trust: tuple[float, float] = SONAR_TRUST
    laser_trust: tuple[float, float] = LASER_TRUST

    def to_dict(self) -> dict[str, Any]:
        """The configuration as plain JSON-able values."""
        return asdict(self)


def check_config(config: BuildConfig) -> FilterPreset:
    """Refuse an impossible configuration (DflogError naming the key); returns the preset."""
    def fail(key: str, value: object, expected: str) -> DflogError:
        return ConfigError(f"build config: {key} {value!r}, expected {expected}")

    if not (math.isfinite(config.resolution) and config.resolution > 0):
        raise fail("resolution", config.resolution, "a positive cell size in metres")
    if config.fusion not in FUSION_RULES:
        raise fail("fusion", config.fusion, f"one of {', '.join(FUSION_RULES)}")
    snapshot = config.snapshot
    if isinstance(snapshot, str):
        if snapshot not in SNAPSHOT_MODES:
            raise fail("snapshot", snapshot, f"one of {', '.join(SNAPSHOT_MODES)} or seconds")
    elif isinstance(snapshot, bool) or not (math.isfinite(snapshot) and snapshot > 0):
        raise fail("snapshot period", snapshot, "a positive number of seconds")
    if config.extent is not None:
        x_min, y_min, x_max, y_max = config.extent
        if not (all(math.isfinite(v) for v in config.extent) and x_min < x_max
                and y_min < y_max):
            raise fail("extent", config.extent,
                       "finite (x_min, y_min, x_max, y_max) with x_min < x_max, y_min < y_max")
    if config.max_pose_gap is not None and not config.max_pose_gap > 0:
        raise fail("max_pose_gap", config.max_pose_gap, "a positive number of seconds")
    if config.clamp is not None and not 0.0 < config.clamp[0] < 0.5 < config.clamp[1] < 1.0:
        raise fail("clamp", config.clamp, "(p_min, p_max) with 0 < p_min < 0.5 < p_max < 1")
    for key in ("sonar_tolerance", "laser_tolerance"):
        value = getattr(config, key)
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise fail(key, value, "a tolerance >= 0 in metres, or None")
    parse_no_return(config.sonar_no_echo, "sonar_no_echo", laser=False)
    parse_no_return(config.laser_no_return, "laser_no_return", laser=True)
    if config.sonar_region_two not in REGION_TWO:
        raise fail("sonar_region_two", config.sonar_region_two, f"one of {', '.join(REGION_TWO)}")
    if config.laser_footprint not in LASER_FOOTPRINTS:
        raise fail("laser_footprint", config.laser_footprint,
                   f"one of {', '.join(LASER_FOOTPRINTS)}")
    beta = config.sonar_beam_half_angle
    if beta is not None and not 0.0 < beta < math.pi / 2:
        raise fail("sonar_beam_half_angle", beta, "radians in (0, pi/2)")
    cap = config.readings_per_pose
    if cap is not None and (isinstance(cap, bool) or not isinstance(cap, int) or cap < 1):
        raise fail("readings_per_pose", cap, "an integer >= 1, or None")
    if not 0.0 < config.max_occupied <= 1.0:
        raise fail("max_occupied", config.max_occupied, "a probability in (0, 1]")
    if isinstance(config.laser_group, bool) or not (isinstance(config.laser_group, int)
                                                    and config.laser_group >= 1):
        raise fail("laser_group", config.laser_group, "an integer >= 1")
    half_angle = config.laser_beam_half_angle
    if half_angle is not None and not 0.0 < half_angle < math.pi / 2:
        raise fail("laser_beam_half_angle", half_angle, "radians in (0, pi/2)")
    if not isinstance(config.conventional, ConventionalParams):
        raise fail("conventional", config.conventional, "a ConventionalParams")
    if config.conventional_baseline not in BASELINES:
        raise fail("conventional_baseline", config.conventional_baseline,
                   f"one of {', '.join(BASELINES)}")
    for key in ("sonar_trust", "laser_trust"):
        bounds = getattr(config, key)
        if not (isinstance(bounds, tuple | list) and len(bounds) == 2
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in bounds)
                and 0.0 < bounds[0] < 0.5 < bounds[1] < 1.0):
            raise fail(key, bounds, "(low, high) with 0 < low < 0.5 < high < 1")
    from analysis.filters import load_preset

    return load_preset(config.filter_preset)


# The defaults before the real-data study (docs/real-data.md), kept by name. One difference is
# unavoidable: a no echo no longer gets Murphy's Region II (occupied evidence near R).
RECIPES: dict[str, BuildConfig] = {
    "paper-v1": BuildConfig(sonar_tolerance=0.1, laser_tolerance=0.05, sonar_no_echo="clear:R",
                            laser_no_return="clear:R", sonar_region_two="murphy",
                            laser_footprint="wedge"),
}
