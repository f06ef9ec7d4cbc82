"""Rebuilding the maps from a recording: the Python API (see docs/python-api.md).

    from analysis import BuildConfig, build_maps, iter_build, open_recording
    result = build_maps("session.mcap", BuildConfig(resolution=0.05))
    result.grids["fused"].prob          # float64 [H, W], 0.5 = never observed
    for snapshot in iter_build("session.mcap", BuildConfig(snapshot="station")):
        snapshot.step, snapshot.stamp_ns, snapshot.grids

The names are imported on first use, so that ``import analysis.<module>`` stays light; the
functions even later, on their first call, so that ``from analysis import build_maps`` loads
neither numba nor polars (``analysis.lazy.DeferredFunction``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from analysis.lazy import lazy_exports

if TYPE_CHECKING:  # what the names are, for type checkers
    from analysis.figures import grid_figure
    from analysis.outputs import ProbabilityGrid
    from analysis.rebuild import (
        GRID_NAMES,
        BuildConfig,
        BuildReport,
        BuildResult,
        MapBuild,
        Snapshot,
        build_maps,
        iter_build,
    )
    from dflog.recording.reader import open_recording

_HOMES = {
    "GRID_NAMES": "analysis.rebuild",
    "BuildConfig": "analysis.rebuild",
    "BuildReport": "analysis.rebuild",
    "BuildResult": "analysis.rebuild",
    "MapBuild": "analysis.rebuild",
    "Snapshot": "analysis.rebuild",
    "build_maps": "analysis.rebuild",
    "iter_build": "analysis.rebuild",
    "ProbabilityGrid": "analysis.outputs",
    "grid_figure": "analysis.figures",
    "open_recording": "dflog.recording.reader",
}
_FUNCTIONS = ("build_maps", "iter_build", "grid_figure", "open_recording")

__all__ = [  # each imported on first use by __getattr__
    "GRID_NAMES", "BuildConfig", "BuildReport", "BuildResult", "MapBuild", "ProbabilityGrid",
    "Snapshot", "build_maps", "grid_figure", "iter_build", "open_recording",
]


__getattr__, __dir__ = lazy_exports(__name__, _HOMES, deferred=_FUNCTIONS)
