"""Judge any map against a blueprint, and two maps against each other (``dflog score``,
``dflog compare``; the rules are in docs/metrics.md, "Scoring any map").

A map comes from one of three places (``read_maps``):

- a ROS map_server map (``.yaml`` + its PGM or PNG image), read as map_server reads it
  (``dflog.world.blueprint.load_map_server``: mode, negate, thresholds); its probability is the
  occupancy it gives, percent / 100 (trinary: 1, 0, and 0.5 for unknown; scale: the scaled
  value; raw: the pixel's value when 0..100), unknown cells 0.5 and not known;
- a ``dflog build`` folder: every grid's ``<name>.npz`` (the build's own float64
  probabilities and known mask, not its thresholded PGM; an older build's float32
  ``<name>.prob.npy`` and ``<name>.known.npy``) on the frame of its summary;
- a build's ``grids.mcap``: the last snapshot of every ``/grid/<name>`` channel (percent, so
  rounded to 0.01).

Scoring (``score_map``): without a transform the map is scored on its own frame, the blueprint
rasterised at the map's cell size and put on it, exactly as ``dflog metrics`` scores a build.
With one (given, or found by ``analysis.register``), the map is resampled onto the blueprint's
frame at the map's own cell size by nearest neighbour: each cell takes the map cell its centre
falls in once carried back by the inverse transform. A map's cell size is never changed, so no
wall is thinned by coarsening; the blueprint comes to the map's cell size instead.

Observable faces (the boundary scores): from the views of a recording (the one given, in the
map's frame, moved by the same transform), else from the blueprint's stations, each a
360-degree view of ``STATION_RANGE_M``, else none (the boundary scores are NaN).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analysis.align import blueprint_on
from analysis.metrics import MetricOptions, blueprint_metrics, evaluation_region
from analysis.observable import View, observable
from analysis.outputs import DECISION_THRESHOLD, SUMMARY_JSON, ProbabilityGrid
from analysis.register import Transform, register, residual
from dflog.errors import DflogError
from dflog.recording.contract import GRID_PREFIX
from dflog.world.blueprint import FREE, OCCUPIED, Blueprint, GridFrame
from dflog.world.files import check_regular

# The views of a station: all round, as far as the paper rig's laser reaches (Hokuyo
# UBG-04LX-F01, 5.6 m): the robot turns on the spot at a stop-and-go station.
STATION_RANGE_M = 5.6
# An alignment that puts fewer of the map's occupied cells within one cell of a wall than this
# has found no overlap: the map and the blueprint share nothing it could lay onto each other.
MIN_ALIGNED_SHARE = 0.2
# The keys map_server itself requires of a map YAML (ROS wiki, map_server, "YAML format").
MAP_YAML_KEYS = ("image", "resolution", "origin", "occupied_thresh", "free_thresh", "negate")
_PGM_MAGIC = (b"P5", b"P2")
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class MapInput:
    """One grid of an input: the input as named, the grid's name, the grid, and for a build
    the recording it names (a file name) and its build configuration."""

    source: str
    name: str
    grid: ProbabilityGrid
    recording: str | None = None
    config: dict[str, Any] | None = None


@dataclass(frozen=True)
class Alignment:
    """The transform a map was scored under, how it was had ("given" or "found"), and its
    residual: the mean distance (m) of the map's occupied cells to the blueprint's nearest and
    the share within one cell of one."""

    transform: Transform
    how: str
    chamfer_mean_m: float
    within_one_cell: float

    def rows(self) -> dict[str, float]:
        """The alignment as metric rows."""
        return {"transform_x_m": self.transform.x, "transform_y_m": self.transform.y,
                "transform_yaw_deg": math.degrees(self.transform.yaw),
                "align_chamfer_mean_m": self.chamfer_mean_m,
                "align_within_one_cell": self.within_one_cell}


@dataclass(frozen=True)
class Score:
    """Every blueprint metric of one grid, the alignment it was scored under (None: its own
    frame) and where its observable faces came from."""

    values: dict[str, float]
    alignment: Alignment | None
    faces: str
    notes: list[str] = field(default_factory=list)


# --- reading maps ------------------------------------------------------------------------------

def read_maps(path: str) -> list[MapInput]:
    """The grids of a map_server YAML, a build folder or a build's grids.mcap; DflogError
    (exit status 2) naming the file and the problem."""
    try:
        return _read_maps(Path(path), path)
    except DflogError as error:
        # a map is input like any other: its faults are exit status 2, whatever their kind
        if type(error) is DflogError:
            raise
        raise DflogError(str(error)) from None


def _read_maps(path: Path, source: str) -> list[MapInput]:
    if path.is_dir():
        return read_build_folder(path, source)
    # A FIFO or a device is named for what it is, a missing path as missing.
    check_regular(path, "map file", DflogError)
    if path.suffix in (".yaml", ".yml"):
        return [MapInput(source, path.stem, read_map_server(path))]
    if path.suffix == ".mcap":
        return read_grids_mcap(path, source)
    raise DflogError(f"{source}: not a map: expected a map_server .yaml, a dflog build folder "
                     "or a build's grids.mcap")


def read_map_server(yaml_path: Path) -> ProbabilityGrid:
    """A map_server map as probabilities: percent / 100 where known, 0.5 elsewhere. Requires
    map_server's keys and a PGM or PNG image."""
    import yaml

    from dflog.world.blueprint import load_map_server

    grid = load_map_server(yaml_path)  # names the file and key of any fault it finds
    keys = yaml.safe_load(yaml_path.read_text(encoding="utf-8")) or {}
    missing = [key for key in MAP_YAML_KEYS if key not in keys]
    if missing:
        raise DflogError(f"{yaml_path}: missing {', '.join(missing)}: map_server requires "
                         f"{', '.join(MAP_YAML_KEYS)}")
    image = yaml_path.parent / str(keys["image"])
    with image.open("rb") as stream:
        head = stream.read(8)
    if not (head[:2] in _PGM_MAGIC or head == _PNG_MAGIC):
        raise DflogError(f"{image}: not a PGM or PNG image (expected a map_server map image)")
    data = grid.data
    if data.size == 0 or not (data >= 0).any():
        raise DflogError(f"{yaml_path}: an empty map ({data.shape[1] if data.ndim == 2 else 0}"
                         f" x {data.shape[0]} cells, none known)")
    known = data >= 0
    prob = np.where(known, data.astype(np.float64) / 100.0, 0.5)
    return ProbabilityGrid(prob, known, grid.frame)


def read_build_folder(folder: Path, source: str) -> list[MapInput]:
    """Every grid of a ``dflog build`` folder, by name, with the recording and configuration
    its summary names."""
    summary_path = folder / SUMMARY_JSON
    if not summary_path.is_file():
        raise DflogError(f"{source}: not a dflog build folder (no {SUMMARY_JSON})")
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
        report = summary["report"]
        frame = GridFrame(**report["frame"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise DflogError(f"{summary_path}: not a build summary ({error})") from None
    names = sorted({p.name[:-len(".prob.npy")] for p in folder.glob("*.prob.npy")}
                   | {p.stem for p in folder.glob("*.npz")})
    if not names:
        raise DflogError(f"{source}: a build folder without grids (no <grid>.npz or "
                         "<grid>.prob.npy)")
    maps = []
    for name in names:
        try:
            npz = folder / f"{name}.npz"
            read = npz if npz.exists() else folder / f"{name}.prob.npy"
            # np.load would wait on a FIFO: every grid file is checked to be a regular file.
            check_regular(read, "grid file", DflogError)
            if read == npz:  # float64, as the build made them
                with np.load(npz) as arrays:
                    prob, known = arrays["prob"].astype(np.float64), arrays["known"]
            else:  # an older build: float32 probabilities
                prob = np.load(read).astype(np.float64)
                check_regular(folder / f"{name}.known.npy", "grid file", DflogError)
                known = np.load(folder / f"{name}.known.npy")
            known = known.astype(bool)
        except (OSError, ValueError, KeyError) as error:
            raise DflogError(f"{folder / name}: cannot read the grid ({error})") from None
        if prob.shape != (frame.height, frame.width) or known.shape != prob.shape:
            raise DflogError(f"{read}: {prob.shape} cells, the build's frame is "
                             f"{frame.height} x {frame.width}")
        maps.append(MapInput(source, name, ProbabilityGrid(prob, known, frame),
                             report.get("source"), summary.get("config")))
    return maps


def read_grids_mcap(path: Path, source: str) -> list[MapInput]:
    """The last snapshot of every ``/grid/<name>`` channel of a build's grids.mcap."""
    from dflog.recording.reader import open_recording

    recording = open_recording(path)
    topics = sorted(topic for topic in recording.channels if topic.startswith(GRID_PREFIX))
    if not topics:
        raise DflogError(f"{source}: no {GRID_PREFIX} channel: expected a build's grids.mcap (a "
                         "recording is scored by dflog metrics, or built first with dflog build)")
    last: dict[str, Any] = {}
    for topic, _, message in recording.messages(topics=topics):
        last[topic] = message
    session = recording.session
    try:
        config = json.loads(session["config"]) if "config" in session else None
    except ValueError as error:
        raise DflogError(f"{source}: the session's build config is not JSON ({error})") from None
    maps = []
    for topic, message in last.items():
        if (message.origin_qx, message.origin_qy, message.origin_qz) != (0.0, 0.0, 0.0):
            raise DflogError(f"{source}: {topic}: a rotated origin is not supported")
        data = np.asarray(message.data, np.int8).reshape(message.height, message.width)
        known = data >= 0
        prob = np.where(known, data.astype(np.float64) / 100.0, 0.5)
        frame = GridFrame(message.origin_x, message.origin_y, message.resolution,
                          message.width, message.height)
        maps.append(MapInput(source, topic.removeprefix(GRID_PREFIX),
                             ProbabilityGrid(prob, known, frame), session.get("source"), config))
    return maps


# --- views -------------------------------------------------------------------------------------

def station_views(blueprint: Blueprint) -> list[View]:
    """A 360-degree view of ``STATION_RANGE_M`` at each of the blueprint's stations."""
    return [View(float(x), float(y), float(theta), math.pi, STATION_RANGE_M)
            for x, y, theta in blueprint.stations]


def recording_views(path: str, config: dict[str, Any] | None = None) -> list[View]:
    """The views of a recording's sensors (``analysis.observable.plan_views``), planned with
    the build configuration ``config`` (a summary's ``config``; None: the defaults)."""
    from analysis.observable import plan_views
    from analysis.rebuild.plan import plan_build
    from dflog.recording.reader import open_recording

    return plan_views(plan_build(open_recording(path), build_config(config or {})))


def build_config(values: dict[str, Any]) -> Any:
    """A BuildConfig from a summary's ``config`` (JSON: lists for tuples, a table for the
    conventional parameters, null for a default)."""
    from analysis.options import ConventionalParams
    from analysis.rebuild.config import BuildConfig

    keys = {key: tuple(value) if isinstance(value, list) else value
            for key, value in values.items() if value is not None}
    try:
        if isinstance(keys.get("conventional"), dict):
            keys["conventional"] = ConventionalParams(**keys["conventional"])
        return BuildConfig(**keys)
    except TypeError as error:
        raise DflogError(f"build configuration: {error}") from None


def moved_views(views: Sequence[View], transform: Transform) -> list[View]:
    """``views`` (map frame) carried onto the blueprint by ``transform``."""
    moved = []
    for view in views:
        x, y = transform.apply(np.array(view.x), np.array(view.y))
        moved.append(View(float(x), float(y), view.heading + transform.yaw, view.half_fov,
                          view.max_range))
    return moved


# --- placing and aligning ----------------------------------------------------------------------

def place(grid: ProbabilityGrid, transform: Transform, frame: GridFrame) -> ProbabilityGrid:
    """``grid`` laid by ``transform`` onto ``frame``, nearest neighbour: each cell of ``frame``
    takes the grid cell its centre falls in once carried back onto the map; cells the map
    does not cover are 0.5 and unknown."""
    cols, rows = np.meshgrid(np.arange(frame.width), np.arange(frame.height))
    x, y = frame.cell_centre(cols, rows)
    mx, my = transform.inverse().apply(x, y)
    source = grid.frame
    col, row = source.cell_of(mx, my)
    inside = (col >= 0) & (col < source.width) & (row >= 0) & (row < source.height)
    prob = np.full((frame.height, frame.width), 0.5)
    known = np.zeros((frame.height, frame.width), bool)
    prob[inside] = grid.prob[row[inside], col[inside]]
    known[inside] = grid.known[row[inside], col[inside]]
    return ProbabilityGrid(prob, known, frame)


def boundary(occupied: np.ndarray, free: np.ndarray) -> np.ndarray:
    """The occupied cells with a free 4-neighbour: the faces a sensor sees. What both sides of
    an alignment are matched on, since a map draws a wall at its face and a blueprint draws it
    whole; all the occupied cells when none borders a free one (a map without free space)."""
    from scipy import ndimage

    faces = occupied & ndimage.binary_dilation(free, ndimage.generate_binary_structure(2, 1))
    return faces if faces.any() else occupied


def occupied_points(grid: ProbabilityGrid, cells: np.ndarray) -> np.ndarray:
    """Centres [N, 2] (m) of ``cells`` of ``grid``."""
    rows, cols = np.nonzero(cells)
    return np.column_stack(grid.frame.cell_centre(cols, rows)).reshape(-1, 2)


def _occupied(grid: ProbabilityGrid) -> np.ndarray:
    return grid.known & (grid.prob > DECISION_THRESHOLD)


def _free(grid: ProbabilityGrid) -> np.ndarray:
    return grid.known & (grid.prob < DECISION_THRESHOLD)


def align(grid: ProbabilityGrid, reference: ProbabilityGrid) -> Transform:
    """The transform laying ``grid`` onto ``reference`` (``analysis.register``), each side's
    ``boundary`` cells matched."""
    source = boundary(_occupied(grid), _free(grid))
    target = boundary(_occupied(reference), _free(reference))
    return register(occupied_points(grid, source), target, reference.frame)


def measure(grid: ProbabilityGrid, reference: ProbabilityGrid, transform: Transform,
            how: str) -> Alignment:
    """The residual of ``transform``: every occupied cell of ``grid`` against every occupied
    cell of ``reference``."""
    mean, share = residual(occupied_points(grid, _occupied(grid)), _occupied(reference),
                           reference.frame, transform)
    return Alignment(transform, how, mean, share)


def truth_grid(truth: np.ndarray, frame: GridFrame) -> ProbabilityGrid:
    """A blueprint raster as a map (1 on walls, 0 on the floor, unknown beyond)."""
    known = (truth == OCCUPIED) | (truth == FREE)
    return ProbabilityGrid(np.where(truth == OCCUPIED, 1.0, np.where(known, 0.0, 0.5)), known,
                           frame)


def check_overlap(alignment: Alignment, what: str) -> None:
    """Refuse an alignment that found no overlap (``MIN_ALIGNED_SHARE``)."""
    if not alignment.within_one_cell >= MIN_ALIGNED_SHARE:
        raise DflogError(
            f"{what}: --align found no overlap: at best {alignment.within_one_cell:.0%} of the "
            f"map's occupied cells lie within one cell of the reference's (expected at least "
            f"{MIN_ALIGNED_SHARE:.0%}; is it the same place?)")


# --- scoring -----------------------------------------------------------------------------------

def score_map(item: MapInput, blueprint: Blueprint, transform: Transform | None = None,
              find: bool = False, views: Sequence[View] | None = None,
              views_from: str = "", options: MetricOptions | None = None) -> Score:
    """Every blueprint metric of ``item`` against ``blueprint`` (see the module docstring):
    under ``transform``, or the one found (``find``); the boundary scores against the faces
    of ``views`` (map frame, from ``views_from``), else of the blueprint's stations."""
    what = f"{item.source}" + (f" ({item.name})" if item.source != item.name else "")
    grid, alignment = item.grid, None
    try:
        if transform is None and not find:
            frame = grid.frame
            truth = blueprint_on(blueprint, frame)
            placed = grid
        else:
            frame = blueprint.frame.at_resolution(grid.frame.resolution)
            truth = blueprint_on(blueprint, frame)
            reference = truth_grid(truth, frame)
            if find:
                alignment = measure(grid, reference, align(grid, reference), "found")
                check_overlap(alignment, what)
            else:
                assert transform is not None
                alignment = measure(grid, reference, transform, "given")
            placed = place(grid, alignment.transform, frame)
    except DflogError as error:
        raise DflogError(f"{what}: {error}") from None
    if not (placed.known & evaluation_region(truth)).any():
        raise DflogError(f"{what}: the map knows none of the blueprint's cells (they share "
                         "nothing: check the frames, or give --transform or --align)")
    moved = alignment.transform if alignment is not None else Transform()
    notes = []
    if views:
        faces_from = views_from
        sweep = moved_views(views, moved) if not moved.is_identity else list(views)
    elif len(blueprint.stations):
        faces_from = (f"the blueprint's {len(blueprint.stations)} stations (360-degree views "
                      f"of {STATION_RANGE_M:g} m)")
        sweep = station_views(blueprint)
    else:
        faces_from, sweep = "none", []
        notes.append(f"{what}: boundary scores NaN: no recording (--recording) and no stations "
                     "in the blueprint to see its faces from")
    faces = observable(truth, frame, sweep).faces if sweep else None
    values = blueprint_metrics(placed.prob, placed.known, truth, frame.resolution, options,
                               faces)
    return Score(values, alignment, faces_from, notes)


def score_rows(item: MapInput, blueprint: Blueprint, score: Score) -> list[dict[str, object]]:
    """Tidy rows (map, blueprint, grid, metric, value) of one scored grid: the alignment's
    rows first when it was scored under one."""
    values = {**(score.alignment.rows() if score.alignment else {}), **score.values}
    return [{"map": item.source, "blueprint": blueprint.name, "grid": item.name,
             "metric": metric, "value": float(value)} for metric, value in values.items()]


# --- comparing two maps ------------------------------------------------------------------------

@dataclass(frozen=True)
class Comparison:
    """Two maps cell by cell on the first one's frame (``b`` placed there)."""

    a: ProbabilityGrid
    b: ProbabilityGrid
    alignment: Alignment | None
    values: dict[str, float]


def compare(a: ProbabilityGrid, b: ProbabilityGrid, transform: Transform | None = None,
            find: bool = False, what: str = "B") -> Comparison:
    """``b`` laid onto ``a``'s frame (identity, ``transform``, or the one found) and compared:
    occupied-set IoU at 0 and 1 cell (``analysis.octomap_reference.occupancy_iou``), free-set
    IoU, and over the cells both cover, the share where they agree on known/unknown and, of
    the cells both know, the share where they agree on free/occupied."""
    from analysis.octomap_reference import occupancy_iou

    alignment = None
    if find:
        alignment = measure(b, a, align(b, a), "found")
        check_overlap(alignment, what)
    elif transform is not None:
        alignment = measure(b, a, transform, "given")
    placed = place(b, alignment.transform if alignment else Transform(), a.frame)
    covered = place(ProbabilityGrid(b.prob, np.ones(b.prob.shape, bool), b.frame),
                    alignment.transform if alignment else Transform(), a.frame).known
    if not covered.any():
        raise DflogError(f"{what}: lies nowhere on the first map's frame (they share nothing: "
                         "give --transform or --align)")
    occupied_a, occupied_b = _occupied(a), _occupied(placed)
    free_a, free_b = _free(a), _free(placed)
    both = a.known & placed.known & covered
    res = a.frame.resolution
    centres_a, centres_b = occupied_points(a, occupied_a), occupied_points(a, occupied_b)
    values = {
        "occupied_iou_k0": occupancy_iou(centres_a, centres_b, 0, res),
        "occupied_iou_k1": occupancy_iou(centres_a, centres_b, 1, res),
        "free_iou": _iou(free_a, free_b),
        "known_agreement": float(np.mean((a.known == placed.known)[covered])),
        "state_agreement": float(np.mean(((occupied_a == occupied_b)
                                          & (free_a == free_b))[both])) if both.any()
        else float("nan"),
        "occupied_a_cells": float(occupied_a.sum()),
        "occupied_b_cells": float(occupied_b.sum()),
        "occupied_both_cells": float((occupied_a & occupied_b).sum()),
    }
    if alignment is not None:
        values = {**alignment.rows(), **values}
    return Comparison(a, placed, alignment, values)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = int((a | b).sum())
    return float((a & b).sum() / union) if union else float("nan")

