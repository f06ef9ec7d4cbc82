"""What a build is asked to do: ``BuildConfig`` and its validation."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from analysis.conventional import BASELINES, ConventionalParams
from analysis.filters import DEFAULT_PRESET, FilterPreset, load_preset
from analysis.fusion import DEFAULT_FUSION, FUSION_RULES, LASER_TRUST, SONAR_TRUST
from dflog.errors import ConfigError, DflogError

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


@dataclass(frozen=True)
class BuildConfig:
    """How to rebuild the maps.

    - ``resolution``: cell size (m). The grid frame is the blueprint's (resampled to this cell
      size) when the recording has one, else the pose track's bounding box grown by the longest
      sensor range; ``extent`` = (x_min, y_min, x_max, y_max) in metres overrides both.
    - ``filter_preset``: dedicated filter preset name or .toml path (eq. 10, 11).
    - ``fusion``: how the filtered LGMs are fused, one of ``analysis.fusion.FUSION_RULES``.
    - ``conventional``: parameters of the reconstructed thresholding baseline (eq. 1).
    - ``sonar_tolerance``, ``laser_tolerance``: Region I half-width (m) of eq. 2-5.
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
    sonar_tolerance: float = 0.1
    laser_tolerance: float = 0.05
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
        if not (math.isfinite(value) and value >= 0):
            raise fail(key, value, "a tolerance >= 0 in metres")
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
    return load_preset(config.filter_preset)
