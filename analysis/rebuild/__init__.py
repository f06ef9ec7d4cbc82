"""Rebuilding the maps of a recording: ``BuildConfig`` (what to build), ``plan_build`` (the
checked, frozen ``BuildPlan``), ``iter_build`` (the time-stepped run, eq. 2-5 + 8, snapshots of
the six grids) and ``build_maps`` (to the end, with files).

The names are imported on first use, so that ``analysis.rebuild.config`` (what the command line
needs to parse its options) loads without numba, polars or scipy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from analysis.lazy import lazy_exports

if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from analysis.rebuild.config import BASELINE_GRIDS as BASELINE_GRIDS
    from analysis.rebuild.config import DEFAULT_BASELINE as DEFAULT_BASELINE
    from analysis.rebuild.config import GRID_NAMES as GRID_NAMES
    from analysis.rebuild.config import REPORT_GRIDS as REPORT_GRIDS
    from analysis.rebuild.config import SNAPSHOT_MODES as SNAPSHOT_MODES
    from analysis.rebuild.config import BuildConfig as BuildConfig
    from analysis.rebuild.config import check_config as check_config
    from analysis.rebuild.plan import BuildPlan as BuildPlan
    from analysis.rebuild.plan import Sensor as Sensor
    from analysis.rebuild.plan import plan_build as plan_build
    from analysis.rebuild.result import BuildResult as BuildResult
    from analysis.rebuild.result import build_maps as build_maps
    from analysis.rebuild.result import summary as summary
    from analysis.rebuild.run import SCAN_BATCH as SCAN_BATCH
    from analysis.rebuild.run import BuildReport as BuildReport
    from analysis.rebuild.run import MapBuild as MapBuild
    from analysis.rebuild.run import ProgressCallback as ProgressCallback
    from analysis.rebuild.run import Snapshot as Snapshot
    from analysis.rebuild.run import iter_build as iter_build

_HOMES = {
    "BASELINE_GRIDS": "analysis.rebuild.config",
    "DEFAULT_BASELINE": "analysis.rebuild.config",
    "GRID_NAMES": "analysis.rebuild.config",
    "REPORT_GRIDS": "analysis.rebuild.config",
    "SNAPSHOT_MODES": "analysis.rebuild.config",
    "BuildConfig": "analysis.rebuild.config",
    "check_config": "analysis.rebuild.config",
    "BuildPlan": "analysis.rebuild.plan",
    "Sensor": "analysis.rebuild.plan",
    "plan_build": "analysis.rebuild.plan",
    "BuildResult": "analysis.rebuild.result",
    "build_maps": "analysis.rebuild.result",
    "summary": "analysis.rebuild.result",
    "SCAN_BATCH": "analysis.rebuild.run",
    "BuildReport": "analysis.rebuild.run",
    "MapBuild": "analysis.rebuild.run",
    "ProgressCallback": "analysis.rebuild.run",
    "Snapshot": "analysis.rebuild.run",
    "iter_build": "analysis.rebuild.run",
}

__all__ = sorted(_HOMES)  # each imported on first use by __getattr__


__getattr__, __dir__ = lazy_exports(__name__, _HOMES)
