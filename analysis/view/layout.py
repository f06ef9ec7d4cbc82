"""Where everything of the view goes: timelines, entity paths, and the default layout.

Entity tree (every metric quantity in metres, in the map frame, under ``/world``):

    /world                      rotated 180 degrees about x, so the 2D views (y down) show y up
    /world/maps/<grid>/cells    the grid as a segmentation image (class = percent occupied)
    /world/maps/<grid>/blueprint  the blueprint overlay of that grid's view
    /world/blueprint/cells      the blueprint rasterised on the build's grid frame
    /world/blueprint/walls      its features as line strips, coloured by material
    /world/robot, .../body      the robot pose over time and its outline
    /world/trajectory           the path driven so far
    /world/laser                the points of each laser scan
    /world/sonar/<name>         each sonar's cone: a wedge closed by the range arc
    /world/fused_3d/cells       occupied cells of the fused map as boxes, height by probability
    /world/fused_3d/blueprint   the blueprint walls on the floor of the 3D view
    /sonar_range/<name>         sonar ranges as time series
    /metrics/match/<grid>       MATCH score of each grid as the map grows
    /metrics/table1/<block>/<map>  Table 1 block means, conventional and DF
    /log/events, /log/notes     the recording's events, and what the view could not show
    /health/<channel>           messages per second of each channel (the live view)

Timelines: ``time`` (the measurement time, header stamps) and ``step`` (the station number in a
stop-and-go recording, else the number of range readings so far).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from dflog.world.blueprint import GridFrame

TIME = "time"
STEP = "step"

WORLD = "/world"
ROBOT = "/world/robot"
ROBOT_BODY = "/world/robot/body"
TRAJECTORY = "/world/trajectory"
LASER = "/world/laser"
BLUEPRINT_CELLS = "/world/blueprint/cells"
BLUEPRINT_WALLS = "/world/blueprint/walls"
FUSED_3D = "/world/fused_3d"
FUSED_3D_CELLS = "/world/fused_3d/cells"
FUSED_3D_BLUEPRINT = "/world/fused_3d/blueprint"
SONAR_RANGES = "/sonar_range"
MATCH = "/metrics/match"
TABLE1 = "/metrics/table1"
HEALTH = "/health"
EVENTS = "/log/events"
NOTES = "/log/notes"

# The raw readings drawn over every 2D map view.
READINGS = (LASER, "/world/sonar/**", TRAJECTORY, f"{ROBOT}/**")

GRID_TITLES = {
    "sonar": "Sonar LGM",
    "laser": "Laser LGM",
    "conventional": "Conventional (Stepan approach)",
    "df_sonar": "DF sonar",
    "df_laser": "DF laser",
    "fused": "Fused DF map",
}
# The plots' legends lie over the plot: their names are short, so a legend stays small.
LEGEND_NAMES = {
    "sonar": "sonar LGM",
    "laser": "laser LGM",
    "conventional": "conventional",
    "df_sonar": "DF sonar",
    "df_laser": "DF laser",
    "fused": "fused DF",
}
TABLE1_LABELS = {"conventional": "conv", "df": "DF"}  # "P1 conv", "P1 DF"
# Two rows of maps and one of plots share the height equally: at 1600 x 1000 a plot row of
# 2/8 left the legends (7 sonars, 8 Table 1 series) cut off and covering half of each plot.
MAP_ROW_SHARE = PLOT_ROW_SHARE = 1.0

# Row 1 is the paper's Figure 5 (a)-(d): reference, conventional, DF, 3D; row 2 its inputs.
TOP_ROW = ("conventional", "fused")
BOTTOM_ROW = ("sonar", "laser", "df_sonar", "df_laser")


def map_cells(grid: str) -> str:
    return f"/world/maps/{grid}/cells"


def map_blueprint(grid: str) -> str:
    return f"/world/maps/{grid}/blueprint"


def sonar_cone(name: str) -> str:
    return f"/world/sonar/{name}"


def sonar_range(name: str) -> str:
    return f"{SONAR_RANGES}/{name}"


def health_series(channel: str) -> str:
    return f"{HEALTH}{channel}"


def match_series(grid: str) -> str:
    return f"{MATCH}/{grid}"


def table1_series(block: str, which: str) -> str:
    return f"{TABLE1}/{block}/{which}"


class Clock:
    """Recording times (ns) onto the two timelines.

    ``step`` is the station number when ``station_begins`` (stamps of the ``begin <k>`` events)
    is given: k of the latest station begun at or before the time, the first one's before it.
    Otherwise it is the number of range readings (sonar readings and laser scans, mapped or not)
    stamped at or before the time, so a snapshot after n readings is at step n.
    """

    def __init__(self, reading_stamps_ns: np.ndarray,
                 station_begins: Sequence[tuple[int, int]] = ()) -> None:
        self.reading_stamps_ns = np.sort(np.asarray(reading_stamps_ns, np.int64))
        begins = sorted(station_begins)
        self.station_stamps_ns = np.array([stamp for stamp, _ in begins], np.int64)
        self.station_numbers = np.array([number for _, number in begins], np.int64)

    @property
    def by_station(self) -> bool:
        return self.station_stamps_ns.size > 0

    def steps(self, stamp_ns: np.ndarray) -> np.ndarray:
        stamp_ns = np.asarray(stamp_ns, np.int64)
        if self.by_station:
            latest = np.searchsorted(self.station_stamps_ns, stamp_ns, side="right") - 1
            return self.station_numbers[np.clip(latest, 0, None)]
        return np.searchsorted(self.reading_stamps_ns, stamp_ns, side="right").astype(np.int64)

    def columns(self, stamp_ns: np.ndarray) -> list[rr.TimeColumn]:
        """The ``time`` and ``step`` index columns of rows at these stamps."""
        stamp_ns = np.asarray(stamp_ns, np.int64)
        return [rr.TimeColumn(TIME, timestamp=stamp_ns.astype("datetime64[ns]")),
                rr.TimeColumn(STEP, sequence=self.steps(stamp_ns))]

    def set(self, stream: rr.RecordingStream, stamp_ns: int) -> None:
        """Put the stream's clock at one stamp (for data logged row by row)."""
        stream.set_time(TIME, timestamp=np.datetime64(int(stamp_ns), "ns"))
        stream.set_time(STEP, sequence=int(self.steps(np.array([stamp_ns]))[0]))


@dataclass(frozen=True)
class Contents:
    """What the view has to show: the layout leaves out a view with nothing in it."""

    grids: tuple[str, ...]          # built grids, by name
    frame: GridFrame                # the build's grid frame
    sonars: tuple[str, ...]         # sonar names with readings
    has_blueprint: bool
    has_table1: bool
    has_log: bool                   # events or notes
    has_health: bool = False        # channel rates (the live view)
    has_match: bool = True          # MATCH as the map grows (with a blueprint; not live)


def world_to_view() -> rr.Transform3D:
    """The map frame (y up) into the 2D views' frame (y down): a half turn about x, a proper
    rotation, so the 3D view of the same entities is not mirrored."""
    return rr.Transform3D(rotation_axis_angle=rr.RotationAxisAngle(axis=(1, 0, 0), degrees=180))


def view_bounds(frame: GridFrame) -> rrb.VisualBounds2D:
    """The grid's extent in 2D view coordinates (y down: the world's y negated)."""
    x0, y0 = frame.origin_x, frame.origin_y
    x1, y1 = x0 + frame.width * frame.resolution, y0 + frame.height * frame.resolution
    return rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0])


def _map_view(title: str, own: Sequence[str], frame: GridFrame) -> rrb.Spatial2DView:
    return rrb.Spatial2DView(name=title, origin="/", contents=[*own, *READINGS],
                             visual_bounds=view_bounds(frame), background=[24, 24, 28])


def _grid_view(grid: str, contents: Contents) -> rrb.Spatial2DView:
    own = [map_cells(grid)] + ([map_blueprint(grid)] if contents.has_blueprint else [])
    return _map_view(GRID_TITLES[grid], own, contents.frame)


def _whole_recording() -> rrb.TimeAxis:
    """A time axis over the whole recording, whatever the time cursor does."""
    everything = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.infinite())
    return rrb.TimeAxis(view_range=everything)


def _fused_3d_view(frame: GridFrame) -> rrb.Spatial3DView:
    """Figure 5(d): looking at the map from the south, above its near edge."""
    width, height = frame.width * frame.resolution, frame.height * frame.resolution
    centre = (frame.origin_x + width / 2, frame.origin_y + height / 2, 0.0)
    reach = max(width, height)
    eye = rrb.EyeControls3D(position=(centre[0], centre[1] - 1.1 * reach, 0.9 * reach),
                            look_target=centre, eye_up=(0.0, 0.0, 1.0))
    return rrb.Spatial3DView(name="Fused DF map in 3D (Figure 5d)", origin=WORLD,
                             contents=[f"{FUSED_3D}/**"], eye_controls=eye,
                             background=[24, 24, 28])


def _log_columns() -> rrb.TextLogColumns:
    """The step (a station number or a reading count) rather than the full date and time,
    which a quarter of the width cuts to "20..."; level and text."""
    return rrb.TextLogColumns(
        timeline_columns=[rrb.encodings.TimelineColumn(STEP),
                          rrb.encodings.TimelineColumn(TIME, visible=False)],
        text_log_columns=["loglevel", "body"])


ROWS = ("top", "bottom", "plots")  # the layout's rows, top down


@dataclass(frozen=True)
class Panel:
    """One view of the layout: its row (``ROWS``) and the view for what the view has to show,
    None when there is nothing to show (the view is then left out). ``log``, when a panel
    shows data of its own, logs it into the view's stream from the ``ViewPlan``
    (``analysis.view.render``) after everything else."""

    row: str
    view: Callable[[Contents], rrb.View | None]
    log: Callable[[rr.RecordingStream, Any], None] | None = None


PANELS: list[Panel] = []


def register_panel(panel: Panel) -> Panel:
    """Add a view to the layout, after the views of its row registered before it."""
    if panel.row not in ROWS:
        raise ValueError(f"panel row {panel.row!r}: expected one of {', '.join(ROWS)}")
    PANELS.append(panel)
    return panel


def default_layout(contents: Contents) -> rrb.Blueprint:
    """The comparison first: the paper's Figure 5 panels on top (blueprint, conventional, fused
    DF, fused in 3D), the LGMs and their filtered forms below, then the time series and events
    (the registered ``PANELS``, row by row). Views with nothing to show are left out."""
    views = {row: [view for panel in PANELS if panel.row == row
                   and (view := panel.view(contents)) is not None] for row in ROWS}
    rows: list[rrb.Container] = [rrb.Horizontal(*views[row]) for row in ROWS if views[row]]
    plots = bool(views["plots"])
    shares = [MAP_ROW_SHARE] * (len(rows) - plots) + [PLOT_ROW_SHARE] * plots
    return rrb.Blueprint(
        rrb.Vertical(*rows, row_shares=shares, name="dflog view"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIME, play_state="following"),
        collapse_panels=False,
    )


def _grid_panel(grid: str) -> Callable[[Contents], rrb.View | None]:
    return lambda contents: _grid_view(grid, contents) if grid in contents.grids else None


def _plot(name: str, origin: str, shown: Callable[[Contents], bool], legend: str,
          **axes: object) -> Panel:
    return Panel("plots", lambda contents: rrb.TimeSeriesView(
        name=name, origin=origin, axis_x=_whole_recording(),
        plot_legend=rrb.PlotLegend(legend), **axes) if shown(contents) else None)


# The shipped views, in layout order: row 1 is the paper's Figure 5 (a)-(d), row 2 its inputs.
register_panel(Panel("top", lambda contents: _map_view(
    "Blueprint (reference)", [BLUEPRINT_CELLS, BLUEPRINT_WALLS], contents.frame)
    if contents.has_blueprint else None))
for _grid in TOP_ROW:
    register_panel(Panel("top", _grid_panel(_grid)))
register_panel(Panel("top", lambda contents: _fused_3d_view(contents.frame)
                     if "fused" in contents.grids else None))
for _grid in BOTTOM_ROW:
    register_panel(Panel("bottom", _grid_panel(_grid)))
register_panel(_plot("Sonar ranges (m)", SONAR_RANGES, lambda c: bool(c.sonars), "LeftTop"))
register_panel(_plot("MATCH (bits per cell) as the map grows", MATCH,
                     lambda c: c.has_blueprint and c.has_match, "RightBottom"))
# block means are probabilities: the full [0, 1] axis leaves room for the legend
register_panel(_plot("Table 1 block means: conventional vs DF", TABLE1,
                     lambda c: c.has_table1, "RightBottom",
                     axis_y=rrb.ScalarAxis(range=(0.0, 1.0))))
register_panel(_plot("Channel rates (messages/s)", HEALTH, lambda c: c.has_health, "LeftTop"))
register_panel(Panel("plots", lambda contents: rrb.TextLogView(
    name="Events and notes", origin="/log", columns=_log_columns())
    if contents.has_log else None))
del _grid
