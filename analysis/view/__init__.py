"""The Rerun view of a recording: scrub through the mapping, raw readings, LGMs, conventional,
DF and fused maps side by side with the blueprint.

    from analysis.view import write_view
    report = write_view("session.mcap", "session.rrd")   # then: rerun session.rrd

The maps come from the time-stepped build (``analysis.iter_build``): a snapshot at the end of
each stop-and-go station, or every ``DEFAULT_PERIOD_S`` seconds of a continuous drive. What goes
where is in ``analysis.view.layout``. The names are imported on first use, so that the command
line can read ``DEFAULT_PERIOD_S`` and ``analysis.view.serve`` without loading Rerun.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from analysis.lazy import lazy_exports

if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from analysis.view.render import APP_ID as APP_ID
    from analysis.view.render import ViewPlan as ViewPlan
    from analysis.view.render import ViewReport as ViewReport
    from analysis.view.render import default_snapshot as default_snapshot
    from analysis.view.render import spawn_view as spawn_view
    from analysis.view.render import write_view as write_view

DEFAULT_PERIOD_S = 2.0  # snapshot period (s of recording time) of a continuous drive

_HOMES = {name: "analysis.view.render" for name in (
    "APP_ID", "ViewPlan", "ViewReport", "default_snapshot", "spawn_view", "write_view")}

__all__ = ["DEFAULT_PERIOD_S", *sorted(_HOMES)]  # all but the first imported on first use


__getattr__, __dir__ = lazy_exports(__name__, _HOMES)
