"""How the simulated robot moves: stop-and-go between planned stations, or along a path.

The robot turns on the spot towards its next goal, then drives straight at constant speed, so its
true pose is exactly piecewise linear in time between keyframes. Between stations it takes the
shortest route that keeps its distance from every feature of the world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from dflog.errors import ConfigError, DflogError
from dflog.world.se2 import wrap_angle, wrap_angles
from recorders.sim.world import World

Pose = tuple[float, float, float]

DEFAULT_SPEED = 0.3  # m/s
DEFAULT_TURN_RATE = 0.6  # rad/s
NUDGE_DISTANCE = 0.1  # m: closer goals are reached without turning (the operator nudges it)
ROBOT_CLEARANCE = 0.3  # m kept from every feature on the way between stations (ring radius 0.2)
ROUTE_RESOLUTION = 0.05  # m: cell size of the route search


@dataclass(frozen=True)
class Stop:
    """Stop-and-go station ``index``: the robot stands still from ``begin_s`` to ``end_s``.

    ``true_pose`` is where it really stands; ``entered_pose`` is the planned station the operator
    enters, off the truth by the placement error.
    """

    index: int
    begin_s: float
    end_s: float
    true_pose: Pose
    entered_pose: Pose


@dataclass(frozen=True)
class Motion:
    """The true trajectory as keyframes (times in s from the start; theta unwrapped) and the
    stops of a stop-and-go run (empty for a continuous run)."""

    times: np.ndarray  # float64[K], non-decreasing
    poses: np.ndarray  # float64[K, 3]
    stops: tuple[Stop, ...]

    @property
    def duration(self) -> float:
        """Seconds from the start to the last keyframe."""
        return float(self.times[-1])

    def interpolate(self, t: np.ndarray | float) -> np.ndarray:
        """True pose(s) at time(s) ``t`` in s: float64[..., 3], theta unwrapped."""
        t = np.asarray(t, np.float64)
        return np.stack([np.interp(t, self.times, self.poses[:, axis]) for axis in range(3)],
                        axis=-1)

    def pose_at(self, t: np.ndarray | float) -> np.ndarray:
        """True pose(s) at time(s) ``t`` in s: float64[..., 3], theta wrapped to (-pi, pi]."""
        pose = self.interpolate(t)
        pose[..., 2] = wrap_angles(pose[..., 2])
        return pose


class _Driver:
    """Accumulates keyframes: turn on the spot, drive straight, wait."""

    def __init__(self, start: Pose, speed: float, turn_rate: float) -> None:
        if speed <= 0.0 or turn_rate <= 0.0:
            raise DflogError(f"speed {speed} m/s and turn rate {turn_rate} rad/s must be > 0")
        self.speed = speed
        self.turn_rate = turn_rate
        self.times = [0.0]
        self.poses = [np.array(start, np.float64)]

    @property
    def now(self) -> float:
        return self.times[-1]

    @property
    def pose(self) -> np.ndarray:
        return self.poses[-1]

    def _append(self, seconds: float, pose: np.ndarray) -> None:
        self.times.append(self.now + seconds)
        self.poses.append(pose)

    def turn_to(self, heading: float) -> None:
        x, y, theta = self.pose
        delta = wrap_angle(heading - theta)
        if delta != 0.0:
            self._append(abs(delta) / self.turn_rate, np.array([x, y, theta + delta]))

    def drive_to(self, x: float, y: float) -> None:
        x0, y0, _ = self.pose
        distance = float(np.hypot(x - x0, y - y0))
        if distance == 0.0:
            return
        if distance >= NUDGE_DISTANCE:
            self.turn_to(float(np.arctan2(y - y0, x - x0)))
        self._append(distance / self.speed, np.array([x, y, self.pose[2]]))

    def wait(self, seconds: float) -> None:
        self._append(seconds, self.pose.copy())

    def motion(self, stops: tuple[Stop, ...] = ()) -> Motion:
        return Motion(np.array(self.times), np.array(self.poses), stops)


class RoutePlanner:
    """Shortest routes through a world that keep ``clearance`` metres from every segment.

    A straight leg is taken when it is clear; otherwise Dijkstra on an 8-connected grid of the
    cells at least that clear, shortened by cutting every corner a clear straight leg can cut.
    Near a start or goal closer to a feature than ``clearance``, that closer distance is kept.
    """

    def __init__(self, world: World, clearance: float = ROBOT_CLEARANCE,
                 resolution: float = ROUTE_RESOLUTION) -> None:
        self.world = world
        self.clearance = clearance
        self.resolution = resolution
        self._grid: tuple[np.ndarray, np.ndarray] | None = None

    def route(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Waypoints float64[k, 2] from ``start`` (x, y) to ``goal`` (x, y), ending at the goal."""
        start, goal = np.asarray(start, np.float64)[:2], np.asarray(goal, np.float64)[:2]
        floor = min(self.clearance, *self.world.clearance(np.array([start, goal])))
        if self._clear(start, goal, floor):
            return goal[None]
        centres, clearance = self._clearance_grid(start, goal)
        height, width = clearance.shape
        free = clearance.ravel() >= floor
        first, last = (int(np.argmin(np.where(free, np.hypot(*(centres - p).T), np.inf)))
                       for p in (start, goal))
        graph = self._graph(free, height, width)
        distances, previous = dijkstra(graph, indices=first, return_predecessors=True)
        if not np.isfinite(distances[last]):
            raise ConfigError(f"no route from ({start[0]:.2f}, {start[1]:.2f}) to "
                              f"({goal[0]:.2f}, {goal[1]:.2f}) that keeps {floor:.2f} m from "
                              "every feature: move the station or widen the passage")
        cells = [last]
        while cells[-1] != first:
            cells.append(int(previous[cells[-1]]))
        path = np.vstack([start, centres[cells[::-1]][1:-1], goal])
        return self._shortcut(path, floor)

    def _clear(self, a: np.ndarray, b: np.ndarray, floor: float) -> bool:
        samples = max(2, int(np.ceil(np.hypot(*(b - a)) / (self.resolution / 2))) + 1)
        points = a + np.linspace(0.0, 1.0, samples)[:, None] * (b - a)
        return bool(np.all(self.world.clearance(points) >= floor - 1e-9))

    def _shortcut(self, path: np.ndarray, floor: float) -> np.ndarray:
        waypoints, here = [], 0
        while here < len(path) - 1:
            there = next(j for j in range(len(path) - 1, here, -1)
                         if j == here + 1 or self._clear(path[here], path[j], floor))
            waypoints.append(path[there])
            here = there
        return np.array(waypoints)

    def _clearance_grid(self, *points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres float64[H * W, 2] over the world and clearance float64[H, W], once."""
        if self._grid is None:
            corners = np.vstack([self.world.segments[:, :2], self.world.segments[:, 2:],
                                 *points])
            margin = 2.0 * (self.clearance + self.resolution)  # room to go round an end
            low = corners.min(axis=0) - margin
            cells = np.ceil((corners.max(axis=0) + margin - low) / self.resolution).astype(int)
            xs, ys = (low[axis] + (np.arange(cells[axis]) + 0.5) * self.resolution
                      for axis in (0, 1))
            centres = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
            clearance = self.world.clearance(centres).reshape(cells[1], cells[0])
            self._grid = centres, clearance
        return self._grid

    def _graph(self, free: np.ndarray, height: int, width: int) -> coo_matrix:
        index = np.arange(height * width).reshape(height, width)
        ok = free.reshape(height, width)
        sources, targets, lengths = [], [], []
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            rows = slice(0, height - dr)
            a_cols = slice(max(0, -dc), width - max(0, dc))
            b_cols = slice(max(0, dc), width - max(0, -dc))
            both = ok[rows, a_cols] & ok[dr:, b_cols]
            sources.append(index[rows, a_cols][both])
            targets.append(index[dr:, b_cols][both])
            lengths.append(np.full(both.sum(), np.hypot(dr, dc) * self.resolution))
        u, v, w = (np.concatenate(x) for x in (sources, targets, lengths))
        return coo_matrix((np.concatenate([w, w]), (np.concatenate([u, v]),
                                                     np.concatenate([v, u]))),
                          shape=(height * width,) * 2).tocsr()


def stop_and_go(start: Pose, stations: np.ndarray, rng: np.random.Generator, *,
                world: World | None = None, dwell: float = 3.0, speed: float = DEFAULT_SPEED,
                turn_rate: float = DEFAULT_TURN_RATE, placement_sigma: float = 0.015,
                heading_sigma: float = np.radians(1.0)) -> Motion:
    """Drive to each planned station (x, y, theta) in turn and stand there ``dwell`` seconds.

    The robot goes round the features of ``world`` (straight across an empty floor when None)
    and ends up at the station plus a Gaussian placement error (``placement_sigma`` m per axis,
    ``heading_sigma`` rad), as when an operator pushes it onto a floor mark.
    """
    stations = np.asarray(stations, np.float64).reshape(-1, 3)
    if len(stations) == 0:
        raise ConfigError("stop-and-go run: the blueprint plans no stations")
    planner = RoutePlanner(world) if world is not None else None
    driver = _Driver(start, speed, turn_rate)
    stops = []
    for index, planned in enumerate(stations):
        error = rng.normal(0.0, [placement_sigma, placement_sigma, heading_sigma])
        true_x, true_y, true_theta = planned + error
        if planner is not None:
            for x, y in planner.route(driver.pose[:2], planned[:2])[:-1]:
                driver.drive_to(x, y)
        driver.drive_to(true_x, true_y)
        driver.turn_to(true_theta)
        begin = driver.now
        driver.wait(dwell)
        stops.append(Stop(index, begin, driver.now, (true_x, true_y, true_theta),
                          tuple(float(v) for v in planned)))
    return driver.motion(tuple(stops))


def follow_path(start: Pose, waypoints: np.ndarray, *, duration: float | None = None,
                speed: float = DEFAULT_SPEED, turn_rate: float = DEFAULT_TURN_RATE) -> Motion:
    """Drive through the waypoints (x, y; extra columns ignored) once, or, given ``duration``
    seconds, back and forth along them until that time (the last keyframe is at ``duration``)."""
    waypoints = np.asarray(waypoints, np.float64)
    if waypoints.ndim != 2 or waypoints.shape[1] < 2 or len(waypoints) == 0:
        raise DflogError(f"path of shape {waypoints.shape}: expected at least one (x, y) waypoint")
    if duration is not None and not 0.0 < duration < math.inf:
        raise DflogError(f"duration {duration} s: expected a positive number of seconds")
    driver = _Driver(start, speed, turn_rate)
    outward = waypoints[:, :2]
    for x, y in outward:
        driver.drive_to(x, y)
    if duration is None:
        if driver.now == 0.0:
            raise DflogError("path: every waypoint is at the start pose, nothing to drive")
        return driver.motion()
    # Back to the first waypoint, out to the last again, and so on until the time is up.
    legs = np.vstack([outward[-2::-1], outward[1:]])
    while driver.now < duration:
        before = driver.now
        for x, y in legs:
            driver.drive_to(x, y)
        if driver.now == before:
            driver.wait(duration - driver.now)  # a path of one point: stand there
    motion = driver.motion()
    times = np.append(motion.times[motion.times < duration], duration)
    return Motion(times, motion.interpolate(times), ())
