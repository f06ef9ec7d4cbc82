"""Reference floor plans ("blueprints"): vector form, rasterisation, ROS map_server files.

The paper judges its maps against "the blue print of the reference map" (section 6) and by
sample blocks of cells (Table 1). A blueprint holds both: the room as line segments and
polygons, the reference grid's frame, the named sample blocks with their truth, the start cell
and the planned stop-and-go stations and drives. TOML layout (lengths metres, angles degrees)::

    [blueprint]
    name = "env1"
    description = "7 x 6 m lab, glass window in the north wall"   # optional
    start_cell = [72, 63]          # (col, row) of the reference grid
    start_theta_deg = 90.0         # optional, default 0
    segment_thickness = 0.12       # optional, default 0.1: footprint width of segment features

    [frame]                        # the reference grid; row 0 at origin_y (y up)
    origin_x = -0.5
    origin_y = -0.5
    resolution = 0.05
    width = 160                    # cells
    height = 140

    [[feature]]
    name = "west, south and east walls"
    kind = "segment"               # a polyline of >= 2 points, or "polygon" (>= 3, filled)
    material = "wall"              # "wall" | "glass" | "absorbent" | "obstacle" | "mirror"
    points = [[2.0, 6.0], [0.0, 6.0], [0.0, 0.0]]

    [[sample]]                     # a block of cells: rows row..row+rows-1, cols col..col+cols-1
    name = "P1"
    row = 8
    col = 30
    rows = 4
    cols = 34
    truth = "occupied"             # or "free"
    added = true                   # optional, default false: a block dflog adds, not one of
                                   # the paper's Table 1 (Table 1 output marks it)

    [[station]]                    # a stop-and-go station, in the order they are visited
    x = 3.125
    y = 2.675
    theta_deg = 90.0

    [[path]]                       # optional: a continuous drive through waypoints
    name = "tour"
    waypoints = [[1.0, 1.0], [5.0, 1.0]]

A blueprint read from a map_server YAML has no features: its grid is kept as ``raster`` and the
TOML form stores it in a ``[raster]`` table, ``rows`` top (highest y) first, one character per
cell: ``#`` occupied, ``.`` free, ``?`` unknown.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from dflog.errors import ConfigError, DflogError
from dflog.world.files import check_regular, read_text
from dflog.world.raster import region_of
from dflog.world.rig import file_degrees
from dflog.world.toml_checker import TomlChecker, parse_toml

UNKNOWN, FREE, OCCUPIED = -1, 0, 100
KINDS = ("segment", "polygon")
MATERIALS = ("wall", "glass", "absorbent", "obstacle", "mirror")
TRUTHS = ("occupied", "free")
DEFAULT_SEGMENT_THICKNESS = 0.1

# map_server's trinary convention (pixel values) and its default thresholds.
PIXEL_OCCUPIED, PIXEL_FREE, PIXEL_UNKNOWN = 0, 254, 205
OCCUPIED_THRESH, FREE_THRESH = 0.65, 0.196
RASTER_CHARS = {OCCUPIED: "#", FREE: ".", UNKNOWN: "?"}

# Cells merely touching a footprint (centre exactly half a cell away) are not covered.
_TOUCH_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class Feature:
    """A wall, window, absorbent surface or obstacle: a polyline ("segment") or a polygon."""

    kind: str
    material: str
    points: np.ndarray  # float64[k, 2], metres in the map frame
    name: str = ""

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Feature) and (self.kind, self.material, self.name) == (
            other.kind, other.material, other.name) and np.array_equal(self.points, other.points)

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class SampleBlock:
    """A named block of cells (Table 1): rows row..row+rows-1, cols col..col+cols-1."""

    name: str
    row: int
    col: int
    rows: int
    cols: int
    truth: str  # "occupied" | "free"
    added: bool = False  # a block dflog adds, not one of the paper's Table 1

    @property
    def cells(self) -> tuple[slice, slice]:
        """Index of the block into a [row, col] array: ``grid.data[block.cells]``."""
        return slice(self.row, self.row + self.rows), slice(self.col, self.col + self.cols)

    @property
    def size(self) -> int:
        """Number of cells ("Total cells" of Table 1)."""
        return self.rows * self.cols


@dataclass(frozen=True)
class GridFrame:
    """Where a grid lies: cell (col, row) spans x from origin_x + col * resolution, y likewise
    from origin_y + row * resolution (row 0 at the bottom, y up)."""

    origin_x: float
    origin_y: float
    resolution: float
    width: int
    height: int

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(left, right, bottom, top) in metres, the outer edges of the grid's cells: what
        matplotlib's ``imshow(data, origin="lower", extent=frame.extent)`` takes."""
        return (self.origin_x, self.origin_x + self.width * self.resolution,
                self.origin_y, self.origin_y + self.height * self.resolution)

    def cell_centre(self, col: Any, row: Any) -> tuple[Any, Any]:
        """Centre (x, y) of cell (col, row); works element-wise on arrays."""
        return (self.origin_x + (np.asarray(col) + 0.5) * self.resolution,
                self.origin_y + (np.asarray(row) + 0.5) * self.resolution)

    def cell_of(self, x: Any, y: Any) -> tuple[Any, Any]:
        """(col, row) of the cell containing (x, y), possibly outside the grid; element-wise."""
        return (np.floor((np.asarray(x) - self.origin_x) / self.resolution).astype(np.int64),
                np.floor((np.asarray(y) - self.origin_y) / self.resolution).astype(np.int64))

    def contains(self, col: int, row: int) -> bool:
        """Whether cell (col, row) lies in the grid."""
        return 0 <= col < self.width and 0 <= row < self.height

    def at_resolution(self, resolution: float) -> GridFrame:
        """The same origin and extent (rounded up to whole cells) at another resolution."""
        def cells(count: int) -> int:
            return max(1, math.ceil(count * self.resolution / resolution - 1e-9))
        return GridFrame(self.origin_x, self.origin_y, resolution, cells(self.width),
                         cells(self.height))


@dataclass(frozen=True, eq=False)
class MapGrid:
    """A trinary map: ``data`` int8[H, W], -1 unknown, 0 free, 100 occupied; row 0 at origin_y."""

    data: np.ndarray
    resolution: float
    origin_x: float
    origin_y: float

    @property
    def frame(self) -> GridFrame:
        height, width = self.data.shape
        return GridFrame(self.origin_x, self.origin_y, self.resolution, width, height)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, MapGrid) and (
            self.resolution, self.origin_x, self.origin_y) == (
            other.resolution, other.origin_x, other.origin_y) and np.array_equal(
            self.data, other.data)

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class DrivePath:
    """A continuous drive: the robot follows the polyline through ``waypoints`` float64[k, 2]."""

    name: str
    waypoints: np.ndarray

    def __eq__(self, other: object) -> bool:
        return isinstance(other, DrivePath) and self.name == other.name and np.array_equal(
            self.waypoints, other.waypoints)

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class Blueprint:
    """A reference floor plan; see the module docstring for its TOML form."""

    name: str
    features: list[Feature]
    frame: GridFrame
    samples: list[SampleBlock]
    start_cell: tuple[int, int]  # (col, row) = (x, y) cell indices
    stations: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (x, y, theta rad)
    paths: list[DrivePath] = field(default_factory=list)
    start_theta: float = 0.0
    segment_thickness: float = DEFAULT_SEGMENT_THICKNESS
    description: str = ""
    raster: MapGrid | None = None  # the grid itself, for a blueprint without features

    def start_pose(self) -> tuple[float, float, float]:
        """(x, y, theta) of the robot's start: the centre of the start cell."""
        x, y = self.frame.cell_centre(*self.start_cell)
        return float(x), float(y), self.start_theta

    def rasterise(self, resolution: float | None = None) -> MapGrid:
        """The reference map as a trinary grid over ``frame`` (at ``resolution`` if given).

        Occupied: every cell a feature's footprint overlaps (glass and absorbent surfaces are
        real boundaries, so they count). A cell is covered when its centre lies within half a
        cell of the footprint (a segment's footprint is ``segment_thickness`` wide, a polygon's
        is its filled interior), so thin walls never leave gaps. Free: the unoccupied cells
        4-connected to the start. Unknown: the rest (beyond the walls).
        """
        frame = self.frame if resolution is None else self.frame.at_resolution(resolution)
        if self.raster is not None:
            return _resample(self.raster, frame)
        occupied = np.zeros((frame.height, frame.width), bool)
        for feature in self.features:
            _cover(occupied, frame, feature, self.segment_thickness)
        col, row = (int(v) for v in frame.cell_of(*self.start_pose()[:2]))
        if occupied[row, col]:
            raise ConfigError(f"blueprint {self.name!r}: start cell {self.start_cell} is inside "
                              "a feature (expected free floor)")
        data = np.full(occupied.shape, UNKNOWN, np.int8)
        data[region_of(~occupied, row, col)] = FREE
        data[occupied] = OCCUPIED
        return MapGrid(data, frame.resolution, frame.origin_x, frame.origin_y)

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Distance (m) from each point of ``xy`` float[N, 2] to the nearest feature footprint.

        Zero inside a footprint. Needs the vector form (a raster blueprint has no features).
        """
        if self.raster is not None:
            raise ConfigError(f"blueprint {self.name!r}: clearance needs vector features, "
                              "this one is a raster")
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        nearest = np.full(len(xy), np.inf)
        for feature in self.features:
            edges = _edges(feature)
            distance = _distance_to_edges(xy[:, 0], xy[:, 1], edges)
            if feature.kind == "polygon":
                distance[_inside(xy[:, 0], xy[:, 1], feature.points)] = 0.0
            else:
                distance = np.maximum(distance - self.segment_thickness / 2, 0.0)
            nearest = np.minimum(nearest, distance)
        return nearest

    def to_toml(self) -> str:
        """The blueprint as TOML text that :func:`parse_blueprint` reads back to an equal one."""
        head: dict[str, Any] = {"name": self.name}
        if self.description:
            head["description"] = self.description
        head["start_cell"] = list(self.start_cell)
        head["start_theta_deg"] = file_degrees(self.start_theta)
        head["segment_thickness"] = self.segment_thickness
        document: dict[str, Any] = {
            "blueprint": head,
            "frame": {"origin_x": self.frame.origin_x, "origin_y": self.frame.origin_y,
                      "resolution": self.frame.resolution, "width": self.frame.width,
                      "height": self.frame.height}}
        if self.raster is not None:
            data = self.raster.data[::-1]
            cells = np.where(data == OCCUPIED, RASTER_CHARS[OCCUPIED], np.where(
                data == FREE, RASTER_CHARS[FREE], RASTER_CHARS[UNKNOWN]))
            document["raster"] = {"rows": ["".join(row) for row in cells]}
        if self.features:
            document["feature"] = [{**({"name": f.name} if f.name else {}), "kind": f.kind,
                                    "material": f.material, "points": f.points.tolist()}
                                   for f in self.features]
        if self.samples:
            document["sample"] = [{"name": s.name, "row": s.row, "col": s.col, "rows": s.rows,
                                   "cols": s.cols, "truth": s.truth,
                                   **({"added": True} if s.added else {})}
                                  for s in self.samples]
        if len(self.stations):
            document["station"] = [{"x": float(x), "y": float(y),
                                    "theta_deg": file_degrees(theta)}
                                   for x, y, theta in self.stations]
        if self.paths:
            document["path"] = [{"name": p.name, "waypoints": p.waypoints.tolist()}
                                for p in self.paths]
        return tomli_w.dumps(document)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Blueprint) and self.to_toml() == other.to_toml()

    __hash__ = None  # type: ignore[assignment]


# --- rasterisation -----------------------------------------------------------------------------

def _edges(feature: Feature) -> np.ndarray:
    """The feature's straight pieces as float[n, 2, 2] (a polygon closes back to its start)."""
    points = feature.points
    if feature.kind == "polygon":
        points = np.vstack([points, points[:1]])
    return np.stack([points[:-1], points[1:]], axis=1)


def _distance_to_edges(x: np.ndarray, y: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Euclidean distance from each point (x, y) to the nearest of ``edges``."""
    nearest = np.full(np.shape(x), np.inf)
    for (ax, ay), (bx, by) in edges:
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        t = np.zeros(np.shape(x)) if length2 == 0 else np.clip(
            ((x - ax) * dx + (y - ay) * dy) / length2, 0.0, 1.0)
        nearest = np.minimum(nearest, np.hypot(x - (ax + t * dx), y - (ay + t * dy)))
    return nearest


def _inside(x: np.ndarray, y: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: whether each point (x, y) lies inside ``polygon`` float[k, 2]."""
    inside = np.zeros(np.shape(x), bool)
    for (ax, ay), (bx, by) in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        if ay == by:
            continue  # a horizontal edge never crosses a horizontal ray
        crosses = (ay > y) != (by > y)
        x_cross = ax + (y - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (x < x_cross)
    return inside


def _cover(occupied: np.ndarray, frame: GridFrame, feature: Feature, thickness: float) -> None:
    """Mark in ``occupied`` the cells whose centre lies within half a cell of the footprint."""
    half_width = thickness / 2 if feature.kind == "segment" else 0.0
    reach = half_width + frame.resolution / 2 - _TOUCH_TOLERANCE * frame.resolution
    low = feature.points.min(axis=0) - reach
    high = feature.points.max(axis=0) + reach
    (c0, r0), (c1, r1) = (frame.cell_of(*low), frame.cell_of(*high))
    c0, r0 = max(int(c0), 0), max(int(r0), 0)
    c1, r1 = min(int(c1), frame.width - 1), min(int(r1), frame.height - 1)
    if c0 > c1 or r0 > r1:
        return
    x, y = frame.cell_centre(*np.meshgrid(np.arange(c0, c1 + 1), np.arange(r0, r1 + 1)))
    covered = _distance_to_edges(x, y, _edges(feature)) < reach
    if feature.kind == "polygon":
        covered |= _inside(x, y, feature.points)
    occupied[r0:r1 + 1, c0:c1 + 1] |= covered


def _resample(grid: MapGrid, frame: GridFrame) -> MapGrid:
    """``grid`` on ``frame``, nearest cell; cells outside the source are unknown."""
    if grid.frame == frame:
        return grid
    x, y = frame.cell_centre(*np.meshgrid(np.arange(frame.width), np.arange(frame.height)))
    col, row = grid.frame.cell_of(x, y)
    inside = (col >= 0) & (col < grid.frame.width) & (row >= 0) & (row < grid.frame.height)
    data = np.full((frame.height, frame.width), UNKNOWN, np.int8)
    data[inside] = grid.data[row[inside], col[inside]]
    return MapGrid(data, frame.resolution, frame.origin_x, frame.origin_y)


# --- TOML form ---------------------------------------------------------------------------------

def load_blueprint(path: str | os.PathLike[str]) -> Blueprint:
    """Read a blueprint: the TOML vector form, or a map_server ``.yaml`` (+ its image)."""
    path = Path(path)
    if path.suffix.lower() in {".yaml", ".yml"}:
        return blueprint_from_grid(load_map_server(path), name=path.stem)
    return parse_blueprint(read_text(path, "blueprint"), source=str(path))


def parse_blueprint(text: str, source: str = "<blueprint>") -> Blueprint:
    """Parse and validate blueprint TOML text; ``source`` names it in error messages."""
    return _BlueprintReader(source).blueprint(parse_toml(text, source))


def blueprint_from_grid(grid: MapGrid, name: str) -> Blueprint:
    """A featureless blueprint around a trinary grid; it starts at the free cell nearest the
    grid's centre (a map_server map says nothing of a start)."""
    rows, cols = np.nonzero(grid.data == FREE)
    if len(rows) == 0:
        raise ConfigError(f"blueprint {name!r}: the map has no free cell to start from")
    height, width = grid.data.shape
    nearest = int(np.argmin((rows - (height - 1) / 2) ** 2 + (cols - (width - 1) / 2) ** 2))
    return Blueprint(name=name, features=[], frame=grid.frame, samples=[],
                     start_cell=(int(cols[nearest]), int(rows[nearest])), raster=grid)


def read_sample_block(checker: TomlChecker, table: dict[str, Any], path: str) -> SampleBlock:
    """A ``[[sample]]`` table as a SampleBlock, checked key by key (ConfigError naming the file
    and key); whether it lies in a grid is the caller's to check. Shared by blueprints and the
    sample files of ``dflog metrics --samples``."""
    checker.check_keys(table, path, {"name", "row", "col", "rows", "cols", "truth"}, {"added"})
    added = table.get("added", False)
    if not isinstance(added, bool):
        raise checker.fail(f"{path}.added", f"expected true or false, got {added!r}")
    return SampleBlock(name=checker.string(table, "name", path),
                       row=checker.integer(table, "row", path),
                       col=checker.integer(table, "col", path),
                       rows=checker.integer(table, "rows", path, minimum=1),
                       cols=checker.integer(table, "cols", path, minimum=1),
                       truth=checker.choice(table, "truth", path, TRUTHS), added=added)


class _BlueprintReader(TomlChecker):
    """Validates a parsed TOML document into a Blueprint."""

    def points(self, table: dict[str, Any], key: str, path: str, minimum: int) -> np.ndarray:
        value = table[key]
        where = f"{path}.{key}"
        if not isinstance(value, list) or len(value) < minimum:
            raise self.fail(where, f"expected a list of at least {minimum} [x, y] points")
        for index, point in enumerate(value):
            if not (isinstance(point, list) and len(point) == 2 and all(
                    isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    for v in point)):
                raise self.fail(f"{where}[{index}]", f"expected [x, y] numbers, got {point!r}")
        return np.array(value, np.float64)

    def feature(self, table: dict[str, Any], path: str) -> Feature:
        self.check_keys(table, path, {"kind", "material", "points"}, {"name"})
        kind = self.choice(table, "kind", path, KINDS)
        return Feature(kind=kind, material=self.choice(table, "material", path, MATERIALS),
                       points=self.points(table, "points", path, 2 if kind == "segment" else 3),
                       name=self.string(table, "name", path) if "name" in table else "")

    def frame(self, document: dict[str, Any]) -> GridFrame:
        table = self.table(document, "frame", "frame")
        self.check_keys(table, "frame", {"origin_x", "origin_y", "resolution", "width",
                                         "height"})
        return GridFrame(self.number(table, "origin_x", "frame"),
                         self.number(table, "origin_y", "frame"),
                         self.positive(table, "resolution", "frame"),
                         self.integer(table, "width", "frame", minimum=1),
                         self.integer(table, "height", "frame", minimum=1))

    def sample(self, table: dict[str, Any], path: str, frame: GridFrame) -> SampleBlock:
        block = read_sample_block(self, table, path)
        if block.row + block.rows > frame.height:
            raise self.fail(f"{path}.rows", f"rows {block.row}..{block.row + block.rows - 1} "
                                            f"leave the grid (height {frame.height})")
        if block.col + block.cols > frame.width:
            raise self.fail(f"{path}.cols", f"cols {block.col}..{block.col + block.cols - 1} "
                                            f"leave the grid (width {frame.width})")
        return block

    def station(self, table: dict[str, Any], path: str) -> tuple[float, float, float]:
        self.check_keys(table, path, {"x", "y", "theta_deg"})
        return (self.number(table, "x", path), self.number(table, "y", path),
                math.radians(self.number(table, "theta_deg", path)))

    def drive(self, table: dict[str, Any], path: str) -> DrivePath:
        self.check_keys(table, path, {"name", "waypoints"})
        return DrivePath(self.string(table, "name", path),
                         self.points(table, "waypoints", path, 2))

    def start_cell(self, head: dict[str, Any], frame: GridFrame) -> tuple[int, int]:
        value = head["start_cell"]
        if not (isinstance(value, list) and len(value) == 2 and all(
                isinstance(v, int) and not isinstance(v, bool) for v in value)):
            raise self.fail("blueprint.start_cell", f"expected [col, row] integers, got {value!r}")
        col, row = value
        if not frame.contains(col, row):
            raise self.fail("blueprint.start_cell", f"{value} lies outside the "
                                                    f"{frame.width} x {frame.height} grid")
        return col, row

    def raster(self, document: dict[str, Any], frame: GridFrame) -> MapGrid:
        table = self.table(document, "raster", "raster")
        self.check_keys(table, "raster", {"rows"})
        rows = table["rows"]
        if not isinstance(rows, list) or len(rows) != frame.height:
            raise self.fail("raster.rows", f"expected {frame.height} strings (frame.height)")
        codes = {char: value for value, char in RASTER_CHARS.items()}
        data = np.empty((frame.height, frame.width), np.int8)
        for index, line in enumerate(rows):
            if not isinstance(line, str) or len(line) != frame.width:
                raise self.fail(f"raster.rows[{index}]",
                                f"expected a string of {frame.width} characters (frame.width)")
            bad = set(line) - set(codes)
            if bad:
                raise self.fail(f"raster.rows[{index}]", f"unexpected character(s) "
                                f"{''.join(sorted(bad))!r} (expected '#', '.' or '?')")
            data[frame.height - 1 - index] = [codes[c] for c in line]
        return MapGrid(data, frame.resolution, frame.origin_x, frame.origin_y)

    def blueprint(self, document: dict[str, Any]) -> Blueprint:
        self.check_keys(document, "", {"blueprint", "frame"},
                        {"feature", "sample", "station", "path", "raster"})
        head = self.table(document, "blueprint", "blueprint")
        self.check_keys(head, "blueprint", {"name", "start_cell"},
                        {"description", "start_theta_deg", "segment_thickness"})
        frame = self.frame(document)
        features = [self.feature(t, f"feature[{i}]")
                    for i, t in enumerate(self.tables(document, "feature"))]
        raster = self.raster(document, frame) if "raster" in document else None
        if raster is not None and features:
            raise self.fail("raster", "a blueprint is either [[feature]]s or a [raster], not both")
        samples = [self.sample(t, f"sample[{i}]", frame)
                   for i, t in enumerate(self.tables(document, "sample"))]
        for index, block in enumerate(samples):
            if block.name in [s.name for s in samples[:index]]:
                raise self.fail(f"sample[{index}].name", f"{block.name!r} is named twice")
        stations = [self.station(t, f"station[{i}]")
                    for i, t in enumerate(self.tables(document, "station"))]
        thickness = (self.positive(head, "segment_thickness", "blueprint")
                     if "segment_thickness" in head else DEFAULT_SEGMENT_THICKNESS)
        return Blueprint(
            name=self.string(head, "name", "blueprint"), features=features, frame=frame,
            samples=samples, start_cell=self.start_cell(head, frame),
            stations=np.array(stations, np.float64).reshape(-1, 3),
            paths=[self.drive(t, f"path[{i}]") for i, t in enumerate(self.tables(document,
                                                                                 "path"))],
            start_theta=math.radians(self.number(head, "start_theta_deg", "blueprint"))
            if "start_theta_deg" in head else 0.0,
            segment_thickness=thickness,
            description=self.string(head, "description", "blueprint")
            if "description" in head else "",
            raster=raster)


# --- ROS map_server YAML + image -----------------------------------------------------------------

def save_map_server(grid: MapGrid, yaml_path: str | os.PathLike[str]) -> None:
    """Write ``grid`` as map_server YAML + a binary PGM beside it (same stem).

    Trinary convention: occupied 0 (black), free 254, unknown 205; image row 0 is the top (the
    highest y). A value v in 0..100 is occupied when v / 100 > occupied_thresh, free when
    v / 100 < free_thresh, unknown otherwise (and for v < 0).
    """
    yaml_path = Path(yaml_path)
    image_path = yaml_path.with_suffix(".pgm")
    probability = grid.data.astype(np.float64) / 100.0
    pixels = np.full(grid.data.shape, PIXEL_UNKNOWN, np.uint8)
    pixels[(grid.data >= 0) & (probability < FREE_THRESH)] = PIXEL_FREE
    pixels[probability > OCCUPIED_THRESH] = PIXEL_OCCUPIED
    height, width = grid.data.shape
    header = f"P5\n{width} {height}\n255\n".encode("ascii")
    yaml_text = (f"image: {image_path.name}\n"
                 "mode: trinary\n"
                 f"resolution: {float(grid.resolution)!r}\n"
                 f"origin: [{float(grid.origin_x)!r}, {float(grid.origin_y)!r}, 0.0]\n"
                 "negate: 0\n"
                 f"occupied_thresh: {OCCUPIED_THRESH}\n"
                 f"free_thresh: {FREE_THRESH}\n")
    try:
        image_path.write_bytes(header + pixels[::-1].tobytes())
        yaml_path.write_text(yaml_text, encoding="utf-8")
    except OSError as error:
        raise DflogError(f"{error.filename}: cannot write map ({error.strerror})") from error


def load_map_server(yaml_path: str | os.PathLike[str]) -> MapGrid:
    """Read map_server YAML and its image (PGM or PNG; modes trinary, scale, raw).

    As map_server does: a pixel's value is the mean of its colour channels, p = (255 - value)
    / 255 (value / 255 with ``negate: 1``); p > occupied_thresh is occupied, p < free_thresh
    free, otherwise unknown (trinary) or 1..99 (scale); a transparent pixel is unknown.
    ``raw`` takes the value itself as the occupancy (0..100, anything else unknown).
    """
    yaml_path = Path(yaml_path)
    keys = _read_map_yaml(yaml_path)
    image_name = keys.get("image")
    if not isinstance(image_name, str):
        raise ConfigError(f"{yaml_path}: image: missing or not a file name")
    resolution = keys.get("resolution")
    if not _finite(resolution) or resolution <= 0:
        raise ConfigError(f"{yaml_path}: resolution: expected a finite number > 0, got "
                          f"{resolution!r}")
    origin = keys.get("origin")
    if not (isinstance(origin, list) and len(origin) == 3 and all(map(_finite, origin))):
        raise ConfigError(f"{yaml_path}: origin: expected [x, y, yaw], finite numbers, got "
                          f"{origin!r}")
    if origin[2] != 0:
        raise ConfigError(f"{yaml_path}: origin: a rotated map (yaw {origin[2]}) is not supported")
    mode = keys.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise ConfigError(f"{yaml_path}: mode: expected trinary, scale or raw, got {mode!r}")
    negate = keys.get("negate", 0)
    if negate not in (0, 1):
        raise ConfigError(f"{yaml_path}: negate: expected 0 or 1, got {negate!r}")
    occupied_thresh = _threshold(keys, "occupied_thresh", OCCUPIED_THRESH, yaml_path)
    free_thresh = _threshold(keys, "free_thresh", FREE_THRESH, yaml_path)
    if free_thresh >= occupied_thresh:
        raise ConfigError(f"{yaml_path}: free_thresh: {free_thresh} must be below "
                          f"occupied_thresh {occupied_thresh}")
    image_path = yaml_path.parent / image_name
    if not image_path.is_file():
        raise ConfigError(f"{yaml_path}: image: no such file {image_path}")
    value, opaque = _read_map_image(image_path)
    if mode == "raw":
        data = np.where((value <= 100) & opaque, value, UNKNOWN)
    else:
        p = value / 255.0 if negate else (255.0 - value) / 255.0
        data = np.full(value.shape, UNKNOWN, np.int16)
        if mode == "scale":
            between = (p >= free_thresh) & (p <= occupied_thresh)
            data[between] = np.rint(99 * (p[between] - free_thresh)
                                    / (occupied_thresh - free_thresh))
        data[p > occupied_thresh] = OCCUPIED
        data[p < free_thresh] = FREE
        data[~opaque] = UNKNOWN
    return MapGrid(data[::-1].astype(np.int8), float(resolution), float(origin[0]),
                   float(origin[1]))


def _finite(value: Any) -> bool:
    """Whether a YAML value is a finite number (a bool is none)."""
    return not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)


def _threshold(keys: dict[str, Any], key: str, default: float, yaml_path: Path) -> float:
    value = keys.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 1:
        raise ConfigError(f"{yaml_path}: {key}: expected a number in [0, 1], got {value!r}")
    return float(value)


def _read_map_image(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(value float64[H, W] 0..255, opaque bool[H, W]) of a map image, row 0 at the top."""
    from PIL import Image  # PIL loads only when a map image is read

    check_regular(path, "map image")
    try:
        with Image.open(path) as image:
            if image.mode == "P":
                image = image.convert("RGBA")
            if image.mode not in ("1", "L", "LA", "RGB", "RGBA"):
                raise ConfigError(f"{path}: unsupported image mode {image.mode} "
                                  "(expected 8-bit grey or colour)")
            pixels = np.asarray(image, dtype=np.float64)
            if image.mode == "1":
                pixels = pixels * 255.0
    except OSError as error:
        raise ConfigError(f"{path}: cannot read map image ({error})") from error
    if pixels.ndim == 2:
        return pixels, np.ones(pixels.shape, bool)
    channels = pixels.shape[2]
    has_alpha = channels in (2, 4)
    colour = pixels[..., : channels - 1] if has_alpha else pixels
    opaque = pixels[..., -1] == 255 if has_alpha else np.ones(pixels.shape[:2], bool)
    return colour.mean(axis=2), opaque


def _read_map_yaml(path: Path) -> dict[str, Any]:
    """The ``key: value`` mapping of a map_server YAML file."""
    import yaml  # PyYAML loads only when a map_server file is read

    text = read_text(path, "map YAML")
    try:
        keys = yaml.safe_load(text)
    except yaml.YAMLError as error:
        # the context mark is where the faulty construct starts, the problem mark where the
        # parser gave up (often the next line)
        mark = getattr(error, "context_mark", None) or getattr(error, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        problem = getattr(error, "problem", None) or error
        raise ConfigError(f"{where}: not valid YAML ({problem})") from None
    if keys is None:
        return {}
    if not isinstance(keys, dict):
        raise ConfigError(f"{path}: expected 'key: value' lines, got a {type(keys).__name__}")
    return keys
