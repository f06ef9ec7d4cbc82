"""Procedurally generated rooms: ``generated_blueprint(seed)``, the blueprint ``random-<seed>``.

A study's sample size is the number of distinct rooms, so besides the six shipped ones the
simulator takes ``random:SEED``: a room drawn from ``numpy.random.default_rng(SEED)`` alone, the
same for the same seed on every machine. Every draw below is uniform unless said otherwise;
lengths are rounded to 0.05 m (room sides to 0.1 m), headings to whole degrees.

- **Shape**: width and depth each in [4, 10] m; a rectangle, or (probability 0.35) an L: a
  notch of 30-50 % of each side cut from one of the four corners. The outline's south-west
  corner is (0, 0).
- **Walls**: ``segment`` features along the outline, one ``segment_thickness`` in [0.10, 0.20]
  m for the room. Sections of the outline are other materials, each a 2-point segment lying in
  a gap of the wall polylines (as env1's window), at most one a straight wall, at least 0.2 m
  from its corners: 0, 1 or 2 glass windows (probabilities 0.2, 0.5, 0.3), 1-3 m long; a
  mirror (probability 0.3), 1.5-4 m; 0, 1 or 2 absorbent panels (0.4, 0.4, 0.2), each the
  whole wall (probability 0.5) or 1 m to all but 0.4 m of it.
- **Clutter**: 0-6 ``obstacle`` polygons, each a box (probability 0.45; sides 0.4-0.9 m,
  turned 0-89 deg), a table (0.3; 1.0-1.8 x 0.6-1.0 m, along or across the room) or a pillar
  (0.25; a square of 0.3-0.5 m or an octagon of radius 0.15-0.3 m), kept ``OBSTACLE_GAP`` from
  the walls and from each other (up to 30 tries each; one that does not fit is left out).
- **Stations**: 6-12 stop-and-go stations at cell centres ``STATION_CLEARANCE`` from every
  footprint, ``STATION_SPACING`` apart, all in the part of the floor the first one reaches
  through cells ``REACH_CLEARANCE`` clear (a 4-connected flood fill), visited nearest first;
  each faces a point drawn along the outline, so the laser and the front sonars look at a wall
  at a random angle. The start is the first station.
- **Drive**: one ``[[path]]`` "tour" from the first station through every station and back,
  its legs cut straight wherever the flood-filled floor lets them.

A room that cannot take its stations is drawn again from the same generator, so the seed still
decides everything. The reference grid is 0.05 m, with a 0.5 m margin round the outline, and
has no sample blocks (Table 1's are the paper's rooms).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from dflog.errors import DflogError
from dflog.world.blueprint import Blueprint, DrivePath, Feature, GridFrame

NAME_PREFIX = "random-"
RESOLUTION = 0.05  # m: the reference grid
MARGIN = 0.5  # m of grid round the outline
SIDE_RANGE = (4.0, 10.0)  # m: width and depth
THICKNESS_RANGE = (0.10, 0.20)  # m: segment_thickness
STATION_COUNT = (6, 12)  # inclusive
OBSTACLE_COUNT = (0, 6)  # inclusive, before any that do not fit are left out
# The simulator's route planner keeps recorders.sim.motion.ROBOT_CLEARANCE (0.3 m) from every
# feature. A floor cell twice the grid step clearer than that keeps every point of a leg
# between two such neighbouring cells, and the planner's own cells next to it, 0.3 m clear.
ROUTE_CLEARANCE = 0.3
REACH_CLEARANCE = ROUTE_CLEARANCE + 2 * RESOLUTION
STATION_CLEARANCE = 0.5  # m from every footprint: above REACH_CLEARANCE, room to turn on the spot
STATION_SPACING = 0.7  # m between any two stations
OBSTACLE_GAP = 0.9  # m: wider than two REACH_CLEARANCEs, so the robot passes between any two
_OBSTACLE_TRIES = 30
_ROOM_TRIES = 100
_BOUNDARY_STEP = 0.02  # m between the points an obstacle's outline is checked at
_SIDES = {(0, 1): "north", (0, -1): "south", (1, 0): "east", (-1, 0): "west"}


@dataclass(frozen=True)
class _Section:
    """A stretch of one straight wall of another material: ``start``..``end`` m along it."""

    edge: int
    start: float
    end: float
    material: str
    name: str


@dataclass(frozen=True)
class _Shape:
    """The floor: a ``width`` x ``depth`` rectangle, less for an L the ``notch`` (x0, y0, x1,
    y1) cut from ``corner`` (0 south-west, 1 south-east, 2 north-east, 3 north-west)."""

    width: float
    depth: float
    corner: int = -1
    notch: tuple[float, float, float, float] | None = None

    def outline(self) -> np.ndarray:
        """The corners float64[k, 2], counter-clockwise (the floor on the left of each wall)."""
        corners = [(0.0, 0.0), (self.width, 0.0), (self.width, self.depth), (0.0, self.depth)]
        if self.notch is not None:
            x, y = corners[self.corner]
            x0, y0, x1, y1 = self.notch
            inner_x, inner_y = (x1 if x == 0 else x0), (y1 if y == 0 else y0)
            # Walking counter-clockwise, the south-west and north-east corners are reached
            # along a north-south wall, the other two along an east-west one.
            corners[self.corner:self.corner + 1] = (
                [(x, inner_y), (inner_x, inner_y), (inner_x, y)] if self.corner in (0, 2)
                else [(inner_x, y), (inner_x, inner_y), (x, inner_y)])
        return np.array(corners, np.float64)

    def inside(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether each point (x, y) lies on the floor."""
        floor = (x > 0) & (x < self.width) & (y > 0) & (y < self.depth)
        if self.notch is not None:
            x0, y0, x1, y1 = self.notch
            floor &= ~((x > x0) & (x < x1) & (y > y0) & (y < y1))
        return floor


def generated_blueprint(seed: int) -> Blueprint:
    """The room of ``seed`` (an integer >= 0), named ``random-<seed>``; see the module docstring.

    The same seed gives the same blueprint (equal ``to_toml`` text).
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise DflogError(f"room seed {seed!r}: expected an integer >= 0")
    rng = np.random.default_rng(int(seed))
    for _ in range(_ROOM_TRIES):
        blueprint = _draw_room(rng, f"{NAME_PREFIX}{int(seed)}")
        if blueprint is not None:
            return blueprint
    raise DflogError(f"room seed {seed}: no room out of {_ROOM_TRIES} drawn could take its "
                     "stations")


def _draw_room(rng: np.random.Generator, name: str) -> Blueprint | None:
    """One room drawn from ``rng``, or None when its floor cannot take the stations drawn."""
    shape = _draw_shape(rng)
    thickness = round(float(rng.uniform(*THICKNESS_RANGE)), 2)
    corners = shape.outline()
    sections = _draw_sections(rng, corners)
    features = _walls(corners, sections)
    frame = GridFrame(-MARGIN, -MARGIN, RESOLUTION,
                      round((shape.width + 2 * MARGIN) / RESOLUTION),
                      round((shape.depth + 2 * MARGIN) / RESOLUTION))
    obstacles = _draw_obstacles(rng, shape, features, frame, thickness)
    room = Blueprint(name, features + obstacles, frame, [], (0, 0), segment_thickness=thickness)

    cols, rows = np.meshgrid(np.arange(frame.width), np.arange(frame.height))
    x, y = frame.cell_centre(cols, rows)
    clearance = room.clearance(np.stack([x.ravel(), y.ravel()], axis=1)).reshape(x.shape)
    floor = shape.inside(x, y) & (clearance >= REACH_CLEARANCE)
    count = int(rng.integers(STATION_COUNT[0], STATION_COUNT[1] + 1))
    cells = _draw_stations(rng, floor, clearance >= STATION_CLEARANCE, x, y, count)
    if cells is None:
        return None
    stations = np.array([[round(float(x[r, c]), 3), round(float(y[r, c]), 3),
                          _heading(rng, corners, float(x[r, c]), float(y[r, c]))]
                         for r, c in cells])
    loop = [*cells, cells[0]]
    waypoints = [stations[0, :2]]
    for a, b in itertools.pairwise(loop):
        waypoints += [np.array([round(float(x[r, c]), 3), round(float(y[r, c]), 3)])
                      for r, c in _route(floor, frame, a, b)]
    start_col, start_row = (int(v) for v in frame.cell_of(*stations[0, :2]))
    return Blueprint(
        name=name, features=room.features, frame=frame, samples=[],
        start_cell=(start_col, start_row), stations=stations,
        paths=[DrivePath("tour", np.array(waypoints))], start_theta=float(stations[0, 2]),
        segment_thickness=thickness,
        description=_description(shape, thickness, sections, corners, obstacles))


# --- the outline -------------------------------------------------------------------------------

def _draw_shape(rng: np.random.Generator) -> _Shape:
    width, depth = (round(float(rng.uniform(*SIDE_RANGE)), 1) for _ in range(2))
    if rng.random() >= 0.35:
        return _Shape(width, depth)
    corner = int(rng.integers(4))
    notch_width = _round(width * rng.uniform(0.3, 0.5))
    notch_depth = _round(depth * rng.uniform(0.3, 0.5))
    x0 = 0.0 if corner in (0, 3) else round(width - notch_width, 2)
    y0 = 0.0 if corner in (0, 1) else round(depth - notch_depth, 2)
    return _Shape(width, depth, corner,
                  (x0, y0, round(x0 + notch_width, 2), round(y0 + notch_depth, 2)))


def _draw_sections(rng: np.random.Generator, corners: np.ndarray) -> list[_Section]:
    """Windows, a mirror and panels, each on a straight wall of its own."""
    lengths = np.hypot(*(np.roll(corners, -1, axis=0) - corners).T)
    free = list(range(len(corners)))
    sections: list[_Section] = []

    def place(material: str, name: str, shortest: float, longest: float,
              whole: bool = False) -> None:
        fits = [e for e in free if lengths[e] - 0.4 >= shortest]
        if not fits:
            return
        edge = fits[int(rng.integers(len(fits)))]
        free.remove(edge)
        span = float(lengths[edge])
        if whole:
            sections.append(_Section(edge, 0.0, span, material, name))
            return
        length = _round(rng.uniform(shortest, min(longest, span - 0.4)))
        start = _round(rng.uniform(0.2, span - 0.2 - length))
        sections.append(_Section(edge, start, round(start + length, 2), material, name))

    windows = int(rng.choice(3, p=[0.2, 0.5, 0.3]))
    for number in range(windows):
        place("glass", "window" if windows == 1 else f"window {number + 1}", 1.0, 3.0)
    if rng.random() < 0.3:
        place("mirror", "mirror", 1.5, 4.0)
    panels = int(rng.choice(3, p=[0.4, 0.4, 0.2]))
    for number in range(panels):
        place("absorbent", "panel" if panels == 1 else f"panel {number + 1}", 1.0, math.inf,
              whole=bool(rng.random() < 0.5))
    return sorted(sections, key=lambda s: (s.edge, s.start))


def _walls(corners: np.ndarray, sections: list[_Section]) -> list[Feature]:
    """The outline as wall polylines broken where a section lies, and the sections."""
    pieces: list[tuple[str, str, np.ndarray, np.ndarray]] = []  # material, name, a, b
    for edge, a in enumerate(corners):
        b = corners[(edge + 1) % len(corners)]
        along = (b - a) / np.hypot(*(b - a))
        here = 0.0
        for section in (s for s in sections if s.edge == edge):
            if section.start > here:
                pieces.append(("wall", "", a + here * along, a + section.start * along))
            pieces.append((section.material, section.name, a + section.start * along,
                           a + section.end * along))
            here = section.end
        if here < np.hypot(*(b - a)):
            pieces.append(("wall", "", a + here * along, b))
    if not sections:
        return [Feature("segment", "wall", _rounded([*corners, corners[0]]), "walls")]
    # Start the walk after a section, so that no wall polyline is cut where the walk begins.
    first = next(i for i, piece in enumerate(pieces) if piece[0] != "wall")
    pieces = pieces[first + 1:] + pieces[:first + 1]
    features, run = [], []
    for material, name, a, b in pieces:
        if material == "wall":
            run = run or [a]
            run.append(b)
            continue
        if run:
            features.append(run)
            run = []
        features.append(Feature("segment", material, _rounded([a, b]), name))
    if run:
        features.append(run)
    walls = [f for f in features if isinstance(f, list)]
    names = iter(["walls"] if len(walls) == 1 else [f"walls {n + 1}" for n in range(len(walls))])
    return [Feature("segment", "wall", _rounded(f), next(names)) if isinstance(f, list) else f
            for f in features]


# --- clutter -----------------------------------------------------------------------------------

def _draw_obstacles(rng: np.random.Generator, shape: _Shape, walls: list[Feature],
                    frame: GridFrame, thickness: float) -> list[Feature]:
    count = int(rng.integers(OBSTACLE_COUNT[0], OBSTACLE_COUNT[1] + 1))
    placed: list[Feature] = []
    kinds: dict[str, int] = {}
    for _ in range(count):
        kind = str(rng.choice(["box", "table", "pillar"], p=[0.45, 0.3, 0.25]))
        outline = _obstacle_outline(rng, kind)
        for _ in range(_OBSTACLE_TRIES):
            centre = np.array([_round(rng.uniform(0, shape.width)),
                               _round(rng.uniform(0, shape.depth))])
            candidate = Feature("polygon", "obstacle", _rounded(outline + centre), "")
            if shape.inside(*centre) and _gap(candidate, walls + placed, frame,
                                              thickness) >= OBSTACLE_GAP:
                kinds[kind] = kinds.get(kind, 0) + 1
                placed.append(Feature("polygon", "obstacle", candidate.points,
                                      f"{kind} {kinds[kind]}"))
                break
    return placed


def _obstacle_outline(rng: np.random.Generator, kind: str) -> np.ndarray:
    """The corners of an obstacle of ``kind`` round (0, 0), counter-clockwise."""
    if kind == "pillar" and rng.random() < 0.5:
        radius = _round(rng.uniform(0.15, 0.3))
        angles = np.radians(22.5 + 45.0 * np.arange(8))
        return radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    if kind == "box":
        size, turn = [_round(rng.uniform(0.4, 0.9)) for _ in range(2)], float(rng.integers(90))
    elif kind == "table":
        size = [_round(rng.uniform(1.0, 1.8)), _round(rng.uniform(0.6, 1.0))]
        turn = 90.0 * float(rng.integers(2))
    else:
        size, turn = [_round(rng.uniform(0.3, 0.5))] * 2, 0.0
    half = np.array(size) / 2
    box = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
    c, s = math.cos(math.radians(turn)), math.sin(math.radians(turn))
    return box @ np.array([[c, s], [-s, c]])


def _gap(candidate: Feature, others: list[Feature], frame: GridFrame, thickness: float) -> float:
    """Distance (m) between the footprint of ``candidate`` and those of ``others`` (0 where they
    touch or one holds the other), measured at points ``_BOUNDARY_STEP`` apart on each outline."""
    def nearest(feature: Feature, to: list[Feature]) -> float:
        scratch = Blueprint("scratch", to, frame, [], (0, 0), segment_thickness=thickness)
        return float(scratch.clearance(_boundary(feature)).min())

    obstacles = [f for f in others if f.kind == "polygon"]
    return min([nearest(candidate, others), *(nearest(o, [candidate]) for o in obstacles)])


def _boundary(feature: Feature) -> np.ndarray:
    points = np.vstack([feature.points, feature.points[:1]])
    return np.vstack([a + np.linspace(0.0, 1.0, max(2, math.ceil(np.hypot(*(b - a))
                                                                 / _BOUNDARY_STEP)))[:, None]
                      * (b - a) for a, b in itertools.pairwise(points)])


# --- stations and the drive --------------------------------------------------------------------

def _draw_stations(rng: np.random.Generator, floor: np.ndarray, clear: np.ndarray,
                   x: np.ndarray, y: np.ndarray, count: int) -> list[tuple[int, int]] | None:
    """``count`` (row, col) cells of ``floor & clear``: a first one, then others it reaches
    over ``floor``, each ``STATION_SPACING`` from the rest, nearest first; None when they do
    not fit."""
    rows, cols = np.nonzero(floor & clear)
    if len(rows) == 0:
        return None
    pick = int(rng.integers(len(rows)))
    chosen = [(int(rows[pick]), int(cols[pick]))]
    reached = _flood(floor, chosen[0]) >= 0
    rows, cols = np.nonzero(floor & clear & reached)
    open_ = np.ones(len(rows), bool)
    for _ in range(count - 1):
        r, c = chosen[-1]
        open_ &= np.hypot(x[rows, cols] - x[r, c], y[rows, cols] - y[r, c]) >= STATION_SPACING
        if not open_.any():
            return None
        pick = int(rng.choice(np.flatnonzero(open_)))
        chosen.append((int(rows[pick]), int(cols[pick])))
    order = [chosen.pop(0)]
    while chosen:  # nearest first keeps the drives between stations short
        r, c = order[-1]
        order.append(chosen.pop(int(np.argmin([np.hypot(x[r, c] - x[s], y[r, c] - y[s])
                                               for s in chosen]))))
    return order


def _heading(rng: np.random.Generator, corners: np.ndarray, x: float, y: float) -> float:
    """A heading (rad, whole degrees) from (x, y) to a point drawn along the outline."""
    ends = np.roll(corners, -1, axis=0)
    lengths = np.hypot(*(ends - corners).T)
    along = rng.uniform(0.0, lengths.sum())
    edge = min(int(np.searchsorted(np.cumsum(lengths), along)), len(corners) - 1)
    t = (along - (np.cumsum(lengths)[edge] - lengths[edge])) / lengths[edge]
    px, py = corners[edge] + t * (ends[edge] - corners[edge])
    return math.radians(round(math.degrees(math.atan2(py - y, px - x))) % 360)


def _flood(floor: np.ndarray, source: tuple[int, int]) -> np.ndarray:
    """4-connected steps over ``floor`` from cell ``source`` (row, col); -1 where not reached."""
    steps = np.full(floor.shape, -1, np.int32)
    steps[source] = 0
    front = np.zeros(floor.shape, bool)
    front[source] = True
    step = 0
    while front.any():
        step += 1
        grown = np.zeros_like(front)
        grown[1:] |= front[:-1]
        grown[:-1] |= front[1:]
        grown[:, 1:] |= front[:, :-1]
        grown[:, :-1] |= front[:, 1:]
        front = grown & floor & (steps < 0)
        steps[front] = step
    return steps


def _route(floor: np.ndarray, frame: GridFrame, a: tuple[int, int],
           b: tuple[int, int]) -> list[tuple[int, int]]:
    """Cells (row, col) from ``a`` to ``b`` over ``floor``, ending at ``b``: straight when the
    leg stays on the floor, else down the flood fill from ``b``, each leg reaching the farthest
    cell of it in a straight line (as the simulator's route planner cuts its corners)."""
    if _leg_clear(floor, frame, a, b):
        return [b]
    steps = _flood(floor, b)
    chain = [a]
    while chain[-1] != b:
        r, c = chain[-1]
        chain.append(next((r + dr, c + dc) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))
                          if 0 <= r + dr < floor.shape[0] and 0 <= c + dc < floor.shape[1]
                          and steps[r + dr, c + dc] == steps[r, c] - 1))
    cells, here = [], 0
    while here < len(chain) - 1:
        there = next(j for j in range(len(chain) - 1, here, -1)
                     if j == here + 1 or _leg_clear(floor, frame, chain[here], chain[j]))
        cells.append(chain[there])
        here = there
    return cells


def _leg_clear(floor: np.ndarray, frame: GridFrame, a: tuple[int, int],
               b: tuple[int, int]) -> bool:
    """Whether the straight leg between the centres of cells ``a`` and ``b`` (row, col) stays
    on ``floor`` cells, checked every quarter cell."""
    (ax, bx), (ay, by) = frame.cell_centre(np.array([a[1], b[1]]), np.array([a[0], b[0]]))
    samples = max(2, math.ceil(math.hypot(bx - ax, by - ay) / (frame.resolution / 4)) + 1)
    t = np.linspace(0.0, 1.0, samples)
    cols, rows = frame.cell_of(ax + t * (bx - ax), ay + t * (by - ay))
    return bool(floor[rows, cols].all())


# --- the description ---------------------------------------------------------------------------

def _description(shape: _Shape, thickness: float, sections: list[_Section],
                 corners: np.ndarray, obstacles: list[Feature]) -> str:
    """What the room has, in a line: size, shape, walls, sections and clutter."""
    def side(edge: int) -> str:
        dx, dy = corners[(edge + 1) % len(corners)] - corners[edge]
        length = math.hypot(dx, dy)
        return _SIDES[(round(dy / length), round(-dx / length))]  # outward: right of the walk

    def where(material: str, one: str, preposition: str) -> list[str]:
        sides = [side(s.edge) for s in sections if s.material == material]
        if not sides:
            return []
        unique = list(dict.fromkeys(sides))
        what = one if len(sides) == 1 else f"{len(sides)} {one.split(' ', 1)[1]}s"
        return [f"{what} {preposition} the {_and(unique)} wall{'s' if len(unique) > 1 else ''}"]

    parts = (where("glass", "a glass window", "in") + where("mirror", "a mirror", "in")
             + where("absorbent", "an absorbent panel", "on"))
    kinds = [f.name.split(" ")[0] for f in obstacles]
    clutter = [f"a {kind}" if kinds.count(kind) == 1 else f"{kinds.count(kind)} {plural}"
               for kind, plural in (("table", "tables"), ("box", "boxes"), ("pillar", "pillars"))
               if kind in kinds]
    parts.append(_and(clutter) if clutter else "no obstacles")
    shape_name = "rectangular" if shape.notch is None else "L-shaped"
    return (f"{shape.width:g} x {shape.depth:g} m {shape_name} room, {thickness:.2f} m walls: "
            + ", ".join(parts if len(parts) > 1 else ["plain walls", *parts]))


def _and(items: list[str]) -> str:
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} and {items[-1]}"


def _round(value: float) -> float:
    """``value`` to the nearest 0.05 m."""
    return round(round(float(value) / 0.05) * 0.05, 2)


def _rounded(points: list[np.ndarray] | np.ndarray) -> np.ndarray:
    """Points float64[k, 2] to the mm, so that the TOML text stays short."""
    return np.round(np.array(points, np.float64), 3)
