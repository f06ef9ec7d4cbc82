"""Benchmark of ``dflog score``: maps of a room scored per second, and one ``--align`` of a
building-sized map.

- ``score_maps_per_s``: env1's blueprint raster at 5 cm scored as a map against env1 (every
  blueprint metric, the faces from its stations), in this process, maps per second.
- ``score_align_seconds``: one alignment of a 40 m x 40 m floor (a grid of 8 m rooms with
  doors and a few obstacles) at 5 cm, moved by (1.37 m, -2.21 m, 23 degrees); target (issue
  21) at most 2 s on one core. ``score_align_error_m`` is how far the found transform puts the
  floor's corner from where the known one does.
"""

from __future__ import annotations

import math
import time

import numpy as np

from analysis.register import Transform
from analysis.score import MapInput, align, place, score_map, truth_grid
from dflog.world.blueprint import Blueprint, Feature, GridFrame, load_blueprint
from dflog.world.environments import RECORDINGS

SIDE_M = 40.0
ROOM_M = 8.0
MOVED = Transform(1.37, -2.21, math.radians(23.0))


def _building() -> Blueprint:
    """A 40 m square floor of 8 m rooms, a 1 m door in every inner wall, and obstacles."""
    features = [Feature("segment", "wall", np.array(
        [[0.0, 0.0], [SIDE_M, 0.0], [SIDE_M, SIDE_M], [0.0, SIDE_M], [0.0, 0.0]]))]
    for k in range(1, int(SIDE_M / ROOM_M)):
        at = k * ROOM_M
        for start in np.arange(0.0, SIDE_M, ROOM_M):
            door = start + 2.0 + (k % 3)  # doors at varying places: no symmetry to fool
            features.append(Feature("segment", "wall", np.array([[at, start], [at, door]])))
            features.append(Feature("segment", "wall",
                                    np.array([[at, door + 1.0], [at, start + ROOM_M]])))
            features.append(Feature("segment", "wall", np.array([[start, at], [door, at]])))
            features.append(Feature("segment", "wall",
                                    np.array([[door + 1.0, at], [start + ROOM_M, at]])))
    for x, y, size in ((3.0, 5.0, 0.6), (13.0, 27.0, 1.2), (30.0, 9.0, 0.8), (22.0, 35.0, 0.4)):
        features.append(Feature("polygon", "obstacle", np.array(
            [[x, y], [x + size, y], [x + size, y + size / 2], [x, y + size / 2]])))
    frame = GridFrame(-0.5, -0.5, 0.05, 820, 820)
    return Blueprint("bench-building", features, frame, [], (50, 50))


def _room() -> tuple[Blueprint, MapInput]:
    blueprint = load_blueprint(RECORDINGS / "env1" / "blueprint.toml")
    raster = blueprint.rasterise()
    return blueprint, MapInput("env1", "blueprint", truth_grid(raster.data, raster.frame))


def _maps_per_second(count: int) -> float:
    blueprint, item = _room()
    score_map(item, blueprint)  # the first call loads scipy and compiles the ray kernel
    started = time.perf_counter()
    for _ in range(count):
        score_map(item, blueprint)
    return count / (time.perf_counter() - started)


def _align() -> tuple[float, float]:
    blueprint = _building()
    raster = blueprint.rasterise()
    reference = truth_grid(raster.data, raster.frame)
    moved = place(reference, MOVED.inverse(), GridFrame(-1.0, -14.0, 0.05, 1080, 1080))
    room = _room()[1].grid
    align(room, room)  # scipy's modules load here, not in the measured alignment
    started = time.perf_counter()
    found = align(moved, reference)
    seconds = time.perf_counter() - started
    corner = np.array([[SIDE_M, SIDE_M]])
    mx, my = MOVED.inverse().apply(corner[:, 0], corner[:, 1])
    fx, fy = found.apply(mx, my)
    return seconds, float(np.hypot(fx - corner[0, 0], fy - corner[0, 1])[0])


def run(quick: bool) -> dict[str, float]:
    """Maps of a room scored per second and the seconds of one building-sized alignment."""
    seconds, error = _align()
    return {"score_maps_per_s": _maps_per_second(3 if quick else 20),
            "score_align_seconds": seconds, "score_align_error_m": error}
