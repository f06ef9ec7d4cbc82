"""Speed of the local grid maps, each measured side by side with its baseline in one run.

- Laser: LGM scans per second against OctoMap (``octomap.OcTree(0.05).insertPointCloud``) on the
  same 683-beam scans, ray cast in a rectangular room with a box, 5 cm cells.
- Sonar: LGM readings per second against ``literal_cone_update``, eq. 2-5 and 8 written out cell by
  cell in plain Python (the reference ``tests/test_lgm.py`` proves the LGM equal to).

Rates are per CPU second of this process (``time.process_time``): on a shared machine that is
steadier than wall time, and it charges OctoMap for every OpenMP thread it uses, so both sides
are compared per core. Compiled kernels are warmed up outside the timed loops. The poses and
sonar ranges are handed over as Python floats, as a build hands them: unpacking a row of a numpy
array into numpy scalars costs 2 us, a seventh of a sonar reading's update, and is no part of
either side's work.
"""

from __future__ import annotations

import math
import time

import numpy as np

from analysis import kernels
from analysis.lgm import LogOddsGrid
from analysis.literal import literal_cone_update
from analysis.sensor_model import ConeModel, LaserModel
from dflog.world.blueprint import GridFrame

# The Hokuyo UBG-04LX-F01: 683 steps of 360/1024 deg over 240 deg, 20-5600 mm.
BEAMS = 683
BEAM_STEP = 2.0 * math.pi / 1024
LASER_MAX_RANGE = 5.6
ROOM = (0.0, 0.0, 5.0, 4.0)  # x_min, y_min, x_max, y_max (m)
BOX = (3.0, 2.4, 3.8, 3.0)
FRAME = GridFrame(-0.5, -0.5, 0.05, 120, 100)  # the room and a margin, 5 cm cells
SONAR = ConeModel(beta=math.radians(15), max_range=6.45, tolerance=0.05)


def room_scan(x: float, y: float, yaw: float, rng: np.random.Generator) -> np.ndarray:
    """Ranges of one 683-beam scan from (x, y, yaw) in the room with the box: exact ray casting
    against the segments, 1 cm noise, clipped to 0.3-5 m."""
    angles = yaw + (np.arange(BEAMS) - (BEAMS - 1) / 2) * BEAM_STEP
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    segments = []
    for x0, y0, x1, y1 in (ROOM, BOX):
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        segments += [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    best = np.full(BEAMS, np.inf)
    for (ax, ay), (bx, by) in segments:
        ex, ey = bx - ax, by - ay
        denom = dirs[:, 0] * ey - dirs[:, 1] * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((ax - x) * ey - (ay - y) * ex) / denom
            u = ((ax - x) * dirs[:, 1] - (ay - y) * dirs[:, 0]) / denom
        hit = (t > 0) & (u >= 0) & (u <= 1)
        best = np.where(hit & (t < best), t, best)
    return np.clip(best + rng.normal(0.0, 0.01, BEAMS), 0.3, 5.0)


def _poses(count: int, rng: np.random.Generator) -> np.ndarray:
    """Robot poses (x, y, yaw) in the free part of the room."""
    x = rng.uniform(0.8, 2.6, count)
    y = rng.uniform(0.8, 3.2, count)
    return np.stack([x, y, rng.uniform(-math.pi, math.pi, count)], axis=1)


def laser_figures(scans: int, rng: np.random.Generator) -> dict[str, float]:
    """Laser LGM and OctoMap scans per second on the same scans."""
    import octomap

    poses = _poses(scans, rng).tolist()
    ranges = [room_scan(px, py, yaw, rng) for px, py, yaw in poses]
    angles = (np.arange(BEAMS) - (BEAMS - 1) / 2) * BEAM_STEP
    model = LaserModel.for_scan(BEAM_STEP, LASER_MAX_RANGE, 0.05)

    grid = LogOddsGrid(FRAME)
    grid.update_scan(*poses[0], angles, ranges[0], model)  # compile / load outside the timing
    started = time.process_time()
    for (px, py, yaw), scan in zip(poses, ranges, strict=True):
        grid.update_scan(px, py, yaw, angles, scan, model)
    lgm_rate = scans / (time.process_time() - started)

    clouds = []
    for (px, py, yaw), scan in zip(poses, ranges, strict=True):
        world = yaw + angles
        clouds.append(np.stack([px + scan * np.cos(world), py + scan * np.sin(world),
                                np.zeros(BEAMS)], axis=1))
    tree = octomap.OcTree(0.05)
    started = time.process_time()
    for (px, py, _), cloud in zip(poses, clouds, strict=True):
        tree.insertPointCloud(cloud, np.array([px, py, 0.0]), maxrange=LASER_MAX_RANGE)
    octomap_rate = scans / (time.process_time() - started)
    return {"laser_lgm_scans_per_s": lgm_rate, "laser_octomap_scans_per_s": octomap_rate,
            "laser_lgm_scans_per_s_ratio_vs_octomap": lgm_rate / octomap_rate}


def sonar_figures(readings: int, literal_readings: int,
                  rng: np.random.Generator) -> dict[str, float]:
    """Sonar LGM and literal-reference readings per second on the same kind of readings."""
    frame = FRAME
    poses = _poses(readings, rng).tolist()
    ranges = rng.uniform(0.3, 3.0, readings).tolist()
    grid = LogOddsGrid(frame)
    grid.update_cone(*poses[0], ranges[0], SONAR)
    started = time.process_time()
    for (px, py, yaw), s in zip(poses, ranges, strict=True):
        grid.update_cone(px, py, yaw, s, SONAR)
    lgm_rate = readings / (time.process_time() - started)

    # The literal visits the kernel's outer window, the bounding box of the cone (the kernel then
    # narrows it row by row), found before the timing: the window is no part of the equations,
    # and its first call may load numba (whose start-up the grid's kernels, compiled ahead of
    # time, no longer pay beforehand)
    literal = list(zip(poses[:literal_readings], ranges[:literal_readings], strict=True))
    windows = [kernels.cone_window(frame.origin_x, frame.origin_y, frame.resolution,
                                   frame.width, frame.height, px, py, yaw,
                                   SONAR.max_range if s >= SONAR.max_range
                                   else min(s + SONAR.tolerance, SONAR.max_range), SONAR.beta)
               for (px, py, yaw), s in literal]
    prob = [[0.5] * frame.width for _ in range(frame.height)]
    started = time.process_time()
    for ((px, py, yaw), s), window in zip(literal, windows, strict=True):
        literal_cone_update(prob, frame, px, py, yaw, s, SONAR, window)
    literal_rate = literal_readings / (time.process_time() - started)
    return {"sonar_lgm_readings_per_s": lgm_rate, "sonar_literal_readings_per_s": literal_rate,
            "sonar_lgm_ratio_vs_literal": lgm_rate / literal_rate}


def run(quick: bool) -> dict[str, float]:
    """The suite's figures (``dflog bench --only analysis``)."""
    rng = np.random.default_rng(20240501)
    figures = laser_figures(300 if quick else 3000, rng)
    figures |= sonar_figures(2000 if quick else 20000, 20 if quick else 200, rng)
    return figures
