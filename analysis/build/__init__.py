"""Rebuilding the maps of a recording: ``BuildConfig`` (what to build), ``plan_build`` (the
checked, frozen ``BuildPlan``), ``iter_build`` (the time-stepped run, eq. 2-5 + 8, snapshots of
the six grids) and ``build_maps`` (to the end, with files).

The names are imported on first use, so that ``analysis.build.config`` (what the command line
needs to parse its options) loads without numba, polars or scipy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from analysis.lazy import lazy_exports

if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from analysis.build.config import BASELINE_GRIDS as BASELINE_GRIDS
    from analysis.build.config import DEFAULT_BASELINE as DEFAULT_BASELINE
    from analysis.build.config import GRID_NAMES as GRID_NAMES
    from analysis.build.config import REPORT_GRIDS as REPORT_GRIDS
    from analysis.build.config import SNAPSHOT_MODES as SNAPSHOT_MODES
    from analysis.build.config import BuildConfig as BuildConfig
    from analysis.build.config import check_config as check_config
    from analysis.build.plan import BuildPlan as BuildPlan
    from analysis.build.plan import Sensor as Sensor
    from analysis.build.plan import plan_build as plan_build
    from analysis.build.result import BuildResult as BuildResult
    from analysis.build.result import build_maps as build_maps
    from analysis.build.result import summary as summary
    from analysis.build.run import SCAN_BATCH as SCAN_BATCH
    from analysis.build.run import BuildReport as BuildReport
    from analysis.build.run import MapBuild as MapBuild
    from analysis.build.run import ProgressCallback as ProgressCallback
    from analysis.build.run import Snapshot as Snapshot
    from analysis.build.run import iter_build as iter_build

_HOMES = {
    "BASELINE_GRIDS": "analysis.build.config",
    "DEFAULT_BASELINE": "analysis.build.config",
    "GRID_NAMES": "analysis.build.config",
    "REPORT_GRIDS": "analysis.build.config",
    "SNAPSHOT_MODES": "analysis.build.config",
    "BuildConfig": "analysis.build.config",
    "check_config": "analysis.build.config",
    "BuildPlan": "analysis.build.plan",
    "Sensor": "analysis.build.plan",
    "plan_build": "analysis.build.plan",
    "BuildResult": "analysis.build.result",
    "build_maps": "analysis.build.result",
    "summary": "analysis.build.result",
    "SCAN_BATCH": "analysis.build.run",
    "BuildReport": "analysis.build.run",
    "MapBuild": "analysis.build.run",
    "ProgressCallback": "analysis.build.run",
    "Snapshot": "analysis.build.run",
    "iter_build": "analysis.build.run",
}

__all__ = sorted(_HOMES)  # each imported on first use by __getattr__


__getattr__, __dir__ = lazy_exports(__name__, _HOMES)
