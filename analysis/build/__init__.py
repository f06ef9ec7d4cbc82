"""Rebuilding the maps of a recording: ``BuildConfig`` (what to build), ``plan_build`` (the
checked, frozen ``BuildPlan``), ``iter_build`` (the time-stepped run, eq. 2-5 + 8, snapshots of
the six grids) and ``build_maps`` (to the end, with files).

The names are imported on first use, so that ``analysis.build.config`` (what the command line
needs to parse its options) loads without numba, polars or scipy.
"""

from __future__ import annotations

from analysis.lazy import lazy_exports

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
