"""Rebuilding the maps of a recording: ``BuildConfig`` (what to build), ``plan_build`` (the
checked, frozen ``BuildPlan``), ``iter_build`` (the time-stepped run, eq. 2-5 + 8, snapshots of
the six grids) and ``build_maps`` (to the end, with files)."""

from analysis.build.config import (
    BASELINE_GRIDS,
    DEFAULT_BASELINE,
    GRID_NAMES,
    REPORT_GRIDS,
    SNAPSHOT_MODES,
    BuildConfig,
    check_config,
)
from analysis.build.plan import BuildPlan, Sensor, plan_build
from analysis.build.result import BuildResult, build_maps, summary
from analysis.build.run import (
    SCAN_BATCH,
    BuildReport,
    MapBuild,
    ProgressCallback,
    Snapshot,
    iter_build,
)

__all__ = [
    "BASELINE_GRIDS",
    "DEFAULT_BASELINE",
    "GRID_NAMES",
    "REPORT_GRIDS",
    "SCAN_BATCH",
    "SNAPSHOT_MODES",
    "BuildConfig",
    "BuildPlan",
    "BuildReport",
    "BuildResult",
    "MapBuild",
    "ProgressCallback",
    "Sensor",
    "Snapshot",
    "build_maps",
    "check_config",
    "iter_build",
    "plan_build",
    "summary",
]
