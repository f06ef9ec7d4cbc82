"""What a build is asked to do: ``BuildConfig`` and its validation."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from analysis.options import (
    BASELINES,
    DEFAULT_FUSION,
    DEFAULT_LASER_MODEL,
    DEFAULT_PRESET,
    DEFAULT_SONAR_MODEL,
    FUSION_RULES,
    LASER_TRUST,
    REGION_TWO,
    SONAR_TRUST,
    ConventionalParams,
)
from analysis.sensor_model import model_kind, parse_no_return
from dflog.errors import ConfigError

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
# The grid covers the mapped end points with this many cells to spare (``extent`` rule).
EXTENT_MARGIN_CELLS = 2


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
    - ``sonar_model``, ``laser_model``: each sensor's model by name, one of
      ``analysis.sensor_model.model_names(sensor)`` (``cone``: Murphy's cone, eq. 2-5;
      ``beam``: that cone per laser beam); the keys below configure these two.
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
    sonar_model: str = DEFAULT_SONAR_MODEL
    laser_model: str = DEFAULT_LASER_MODEL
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


def _fail(key: str, value: object, expected: str) -> ConfigError:
    return ConfigError(f"build config: {key} {value!r}, expected {expected}")


def check_config(config: BuildConfig) -> FilterPreset:
    """Refuse an impossible configuration (DflogError naming the key); returns the preset."""
    _check_grid(config)
    _check_models(config)
    _check_laser(config)
    _check_combination(config)
    from analysis.filters import load_preset

    return load_preset(config.filter_preset)


def _check_grid(config: BuildConfig) -> None:
    """The grid and its time: resolution, snapshot, extent, pose gap, clamp."""
    if not (math.isfinite(config.resolution) and config.resolution > 0):
        raise _fail("resolution", config.resolution, "a positive cell size in metres")
    snapshot = config.snapshot
    if isinstance(snapshot, str):
        if snapshot not in SNAPSHOT_MODES:
            raise _fail("snapshot", snapshot, f"one of {', '.join(SNAPSHOT_MODES)} or seconds")
    elif isinstance(snapshot, bool) or not (math.isfinite(snapshot) and snapshot > 0):
        raise _fail("snapshot period", snapshot, "a positive number of seconds")
    if config.extent is not None:
        x_min, y_min, x_max, y_max = config.extent
        if not (all(math.isfinite(v) for v in config.extent) and x_min < x_max
                and y_min < y_max):
            raise _fail("extent", config.extent,
                        "finite (x_min, y_min, x_max, y_max) with x_min < x_max, y_min < y_max")
    if config.max_pose_gap is not None and not config.max_pose_gap > 0:
        raise _fail("max_pose_gap", config.max_pose_gap, "a positive number of seconds")
    if config.clamp is not None and not 0.0 < config.clamp[0] < 0.5 < config.clamp[1] < 1.0:
        raise _fail("clamp", config.clamp, "(p_min, p_max) with 0 < p_min < 0.5 < p_max < 1")
    cap = config.readings_per_pose
    if cap is not None and (isinstance(cap, bool) or not isinstance(cap, int) or cap < 1):
        raise _fail("readings_per_pose", cap, "an integer >= 1, or None")


def _check_models(config: BuildConfig) -> None:
    """The sensor models by name and the keys of the cone model shared by both sensors."""
    model_kind("sonar", config.sonar_model)
    model_kind("laser", config.laser_model)
    for key in ("sonar_tolerance", "laser_tolerance"):
        value = getattr(config, key)
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise _fail(key, value, "a tolerance >= 0 in metres, or None")
    parse_no_return(config.sonar_no_echo, "sonar_no_echo", laser=False)
    parse_no_return(config.laser_no_return, "laser_no_return", laser=True)
    if config.sonar_region_two not in REGION_TWO:
        raise _fail("sonar_region_two", config.sonar_region_two,
                    f"one of {', '.join(REGION_TWO)}")
    beta = config.sonar_beam_half_angle
    if beta is not None and not 0.0 < beta < math.pi / 2:
        raise _fail("sonar_beam_half_angle", beta, "radians in (0, pi/2)")
    if not 0.0 < config.max_occupied <= 1.0:
        raise _fail("max_occupied", config.max_occupied, "a probability in (0, 1]")


def _check_laser(config: BuildConfig) -> None:
    """The laser's footprint, grouping and beam cone."""
    if config.laser_footprint not in LASER_FOOTPRINTS:
        raise _fail("laser_footprint", config.laser_footprint,
                    f"one of {', '.join(LASER_FOOTPRINTS)}")
    if isinstance(config.laser_group, bool) or not (isinstance(config.laser_group, int)
                                                    and config.laser_group >= 1):
        raise _fail("laser_group", config.laser_group, "an integer >= 1")
    half_angle = config.laser_beam_half_angle
    if half_angle is not None and not 0.0 < half_angle < math.pi / 2:
        raise _fail("laser_beam_half_angle", half_angle, "radians in (0, pi/2)")


def _check_combination(config: BuildConfig) -> None:
    """How the LGMs become the other maps: fusion, trust bounds, the conventional baseline."""
    if config.fusion not in FUSION_RULES:
        raise _fail("fusion", config.fusion, f"one of {', '.join(FUSION_RULES)}")
    if not isinstance(config.conventional, ConventionalParams):
        raise _fail("conventional", config.conventional, "a ConventionalParams")
    if config.conventional_baseline not in BASELINES:
        raise _fail("conventional_baseline", config.conventional_baseline,
                    f"one of {', '.join(BASELINES)}")
    for key in ("sonar_trust", "laser_trust"):
        bounds = getattr(config, key)
        if not (isinstance(bounds, tuple | list) and len(bounds) == 2
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in bounds)
                and 0.0 < bounds[0] < 0.5 < bounds[1] < 1.0):
            raise _fail(key, bounds, "(low, high) with 0 < low < 0.5 < high < 1")


# The defaults before the real-data study (docs/real-data.md), kept by name. One difference is
# unavoidable: a no echo no longer gets Murphy's Region II (occupied evidence near R).
RECIPES: dict[str, BuildConfig] = {
    "paper-v1": BuildConfig(sonar_tolerance=0.1, laser_tolerance=0.05, sonar_no_echo="clear:R",
                            laser_no_return="clear:R", sonar_region_two="murphy",
                            laser_footprint="wedge"),
}
