"""Where ``/pose`` comes from on the real robot: the odometry board, the stations prompt, a pose.

- :class:`OdometryBoard` (``source = "odometry"``): a serial board sending pose lines, or wheel
  tick lines that :class:`DiffDrive` turns into a pose with the rig's ``wheel_base`` and
  ``ticks_per_metre`` (protocol in docs/protocols.md). Its poses are composed onto the
  transport's ``start`` pose (where the robot stood in the map when the board was zeroed).
  When the board comes back from an unplug with its clock behind where it would have run to (it
  powered up and zeroed itself), the poses continue from the last one: the motion while it was
  away is the gap.
- :class:`StationsPrompt` (``source = "stations"``, or ``dflog record --stations FILE``): the
  operator drives to each planned station, then confirms it or types the measured pose; the
  pose is published while the robot stands there, between ``dflog.station`` events
  ``begin <k>`` / ``end <k>`` (k from 0, as the simulator writes them).
- :class:`FixedPose` (``source = "fixed"``): one pose, ``[odometry.transport] pose``.
"""

from __future__ import annotations

import math
import os
import queue
import sys
import threading
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dflog.errors import ConfigError, DeviceError
from dflog.recording.contract import STATION_EVENT, station_begin, station_end
from dflog.recording.messages import INFO, PoseStamped
from dflog.world.files import read_text
from dflog.world.rig import OdometrySpec
from dflog.world.se2 import Pose, compose, inverse
from recorders.drivers.board import LineBoard
from recorders.drivers.clock import host_time_ns
from recorders.drivers.sink import Sink
from recorders.protocols.lineproto import encode_sentence

MAP_FRAME = "map"
ODOMETRY_IDENTITY = "ODOMETRY"
BOARD_BAUDRATE = 57600
BOARD_MODES = {"pose": "P", "ticks": "T"}
STATION_POSE_RATE_HZ = 10.0

def pose_from_degrees(value: Any, where: str) -> Pose:
    """``[x, y, theta_deg]`` from a rig or stations file; DflogError naming ``where``."""
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)):
        raise ConfigError(f"{where}: expected [x, y, theta_deg] (metres, degrees), got {value!r}")
    return float(value[0]), float(value[1]), math.radians(float(value[2]))


class DiffDrive:
    """Dead reckoning of a differential-drive base from cumulative wheel ticks.

    Each wheel's travel is ``ticks / ticks_per_metre``; between two samples the base moves
    ``ds = (dl + dr) / 2`` along an arc turning ``dtheta = (dr - dl) / wheel_base``, integrated
    exactly (a straight line when ``dtheta`` is 0). Tick counters are signed 32-bit and may wrap.
    """

    def __init__(self, wheel_base: float, ticks_per_metre: float, start: Pose = (0, 0, 0)):
        self.wheel_base = wheel_base
        self.ticks_per_metre = ticks_per_metre
        self.pose = start
        self._last: tuple[int, int] | None = None

    @staticmethod
    def _delta(new: int, old: int) -> int:
        return (new - old + (1 << 31)) % (1 << 32) - (1 << 31)

    def update(self, left: int, right: int) -> Pose:
        if self._last is not None:
            dl = self._delta(left, self._last[0]) / self.ticks_per_metre
            dr = self._delta(right, self._last[1]) / self.ticks_per_metre
            ds, dtheta = (dl + dr) / 2.0, (dr - dl) / self.wheel_base
            if abs(dtheta) < 1e-12:
                local = (ds, 0.0, 0.0)
            else:
                radius = ds / dtheta
                local = (radius * math.sin(dtheta), radius * (1.0 - math.cos(dtheta)), dtheta)
            self.pose = compose(self.pose, local)
        self._last = (left, right)
        return self.pose


class OdometryBoard(LineBoard):
    """The odometry board on a serial port (``$...*HH`` lines, docs/protocols.md)."""

    what = "odometry board"
    identity_name = ODOMETRY_IDENTITY
    source = "odometry"
    prefix = "odometry"

    def __init__(self, spec: OdometrySpec, sink: Sink, port: str) -> None:
        transport = spec.transport
        super().__init__(sink, port, int(transport.get("baudrate", BOARD_BAUDRATE)))
        self.spec = spec
        self.mode = transport.get("mode", "pose")
        if self.mode not in BOARD_MODES:
            raise ConfigError(f"odometry.transport.mode: expected \"pose\" or \"ticks\", got "
                              f"{self.mode!r}")
        self.rate_hz = float(transport.get("rate_hz", 50.0))
        if not 0 < self.rate_hz <= 1000:
            raise ConfigError(f"odometry.transport.rate_hz: expected 0 < rate <= 1000, got "
                              f"{self.rate_hz!r}")
        self.start = pose_from_degrees(transport.get("start", [0.0, 0.0, 0.0]),
                                       "odometry.transport.start")
        if self.mode == "ticks" and (spec.wheel_base is None or spec.ticks_per_metre is None):
            raise ConfigError("odometry: ticks mode needs wheel_base and ticks_per_metre")
        self._wheels: DiffDrive | None = None
        # (board ms, map pose, host arrival ns) of the last pose
        self._last: tuple[int, Pose, int] | None = None
        self._rebase = False

    def configure(self) -> None:
        period_ms = round(1000.0 / self.rate_hz)
        answer = self.ask(encode_sentence("M", BOARD_MODES[self.mode], period_ms), "M")
        if answer[1:] != ["OK"]:
            raise DeviceError(f"odometry board on {self.port}: refused mode {self.mode} every "
                              f"{period_ms} ms: {','.join(answer)}")
        self.identity["odometry.mode"] = self.mode
        self._rebase = self._last is not None  # connected again: check for a board restart
        if self.mode == "ticks":  # counting resumes from the last pose, whatever the counters
            assert self.spec.wheel_base is not None and self.spec.ticks_per_metre is not None
            self._wheels = DiffDrive(self.spec.wheel_base, self.spec.ticks_per_metre,
                                     self._last[1] if self._last else self.start)

    def latency_ns(self) -> int:
        return round(40 * 10 / self.baudrate * 1e9)  # one sentence on the line

    def _restarted(self, board_ms: int, arrival_ns: int) -> bool:
        """Whether the board's clock is well behind where it would be had it run on since the
        last pose before the reconnection (it powered up again)."""
        if self._last is None:
            return False
        last_ms, _, last_arrival = self._last
        return board_ms < last_ms + (arrival_ns - last_arrival) / 1e6 - 250.0

    def stall_after(self) -> float:
        return max(1.0, 20.0 / self.rate_hz)

    def handle(self, fields: list[str], arrival_ns: int) -> bool:
        if fields[0] not in ("P", "T"):
            return False
        try:
            numbers = [int(field) for field in fields[1:]]
        except ValueError:
            numbers = []
        if len(numbers) != (4 if fields[0] == "P" else 3):
            self.sink.event(self.source, "device", f"malformed sentence {fields!r}")
            return False
        if fields[0] == "P":
            x_mm, y_mm, theta_mrad = numbers[1:]
            board = (x_mm / 1000.0, y_mm / 1000.0, theta_mrad / 1000.0)
            if self._rebase and self._restarted(numbers[0], arrival_ns):
                assert self._last is not None
                self.start = compose(self._last[1], inverse(board))  # the board zeroed itself
                self.sink.event(self.source, "device", "board restarted: poses continue from "
                                "the last one before it went away", INFO)
            self._rebase = False
            pose = compose(self.start, board)
        elif self._wheels is not None:
            pose = self._wheels.update(numbers[1], numbers[2])
        else:
            return False
        self._last = (numbers[0], pose, arrival_ns)
        stamp = self.board_time(numbers[0], arrival_ns)
        self.sink.publish(self.spec.topic, PoseStamped.planar(stamp, MAP_FRAME, *pose), arrival_ns)
        return True


class FixedPose:
    """The robot stands still at one pose: published at ``rate_hz`` for the whole session."""

    def __init__(self, spec: OdometrySpec, sink: Sink) -> None:
        if "pose" not in spec.transport:
            raise ConfigError('odometry.transport.pose: missing (source "fixed" needs '
                              "[x, y, theta_deg])")
        self.pose = pose_from_degrees(spec.transport["pose"], "odometry.transport.pose")
        self.rate_hz = float(spec.transport.get("rate_hz", STATION_POSE_RATE_HZ))
        self.topic = spec.topic
        self.sink = sink
        self.identity = {"odometry.fixed_pose": f"{self.pose[0]} {self.pose[1]} "
                                                f"{math.degrees(self.pose[2])}"}

    def connect(self) -> dict[str, str]:
        return self.identity

    def close(self) -> None:
        """Nothing to close: no device."""

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            now = host_time_ns()
            self.sink.publish(self.topic, PoseStamped.planar(now, MAP_FRAME, *self.pose), now)
            stop.wait(1.0 / self.rate_hz)


def load_stations(path: str | os.PathLike[str]) -> np.ndarray:
    """Planned stations ``[[station]] x, y, theta_deg`` of a TOML file (a blueprint will do):
    float64[k, 3] with theta in radians; DflogError naming the file and key."""
    path = Path(path)
    try:
        document = tomllib.loads(read_text(path, "stations file"))
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not TOML ({error})") from None
    tables = document.get("station")
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"{path}: no [[station]] tables (expected x, y, theta_deg each)")
    stations = []
    for index, table in enumerate(tables):
        where = f"{path}: station[{index}]"
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: expected a table with x, y, theta_deg")
        stations.append(pose_from_degrees([table.get(k) for k in ("x", "y", "theta_deg")],
                                          f"{where} (x, y, theta_deg)"))
    return np.array(stations, np.float64)


class StdinLines:
    """Lines typed by the operator, read by a daemon thread; None on timeout or at the end."""

    def __init__(self, stream=None) -> None:
        self._lines: queue.Queue[str | None] = queue.Queue()
        self.closed = False
        stream = stream or sys.stdin
        threading.Thread(target=self._read, args=(stream,), daemon=True,
                         name="stations prompt").start()

    def _read(self, stream) -> None:
        for line in stream:
            self._lines.put(line.rstrip("\r\n"))
        self._lines.put(None)

    def __call__(self, timeout: float) -> str | None:
        try:
            line = self._lines.get(timeout=timeout)
        except queue.Empty:
            return None
        if line is None:
            self.closed = True
        return line


def parse_typed_pose(text: str) -> Pose | None:
    """``"x y theta_deg"`` (spaces or commas) as a pose; None if it is not three numbers."""
    parts = text.replace(",", " ").split()
    try:
        x, y, theta_deg = (float(part) for part in parts)
    except ValueError:
        return None
    return x, y, math.radians(theta_deg)


class StationsPrompt:
    """Stop-and-go with the operator: confirm (Enter) or type each station's pose.

    ``answer(timeout)`` returns the operator's next line or None; ``say`` shows a prompt.
    ``finished`` is set after the last station.
    """

    def __init__(self, stations: np.ndarray, sink: Sink, topic: str, *,
                 answer: Callable[[float], str | None], say: Callable[[str], None],
                 rate_hz: float = STATION_POSE_RATE_HZ) -> None:
        self.stations = np.asarray(stations, np.float64).reshape(-1, 3)
        self.sink = sink
        self.topic = topic
        self.answer = answer
        self.say = say
        self.rate_hz = rate_hz
        self.finished = threading.Event()
        self.identity = {"odometry.stations": str(len(self.stations))}

    def connect(self) -> dict[str, str]:
        return self.identity

    def close(self) -> None:
        """Nothing to close: the operator is the device."""

    def _wait_line(self, stop: threading.Event, period: float,
                   every: Callable[[], None] | None = None) -> str | None:
        while not stop.is_set():
            line = self.answer(period)
            if line is not None:
                return line
            if getattr(self.answer, "closed", False):
                return None
            if every is not None:
                every()
        return None

    def run(self, stop: threading.Event) -> None:
        count = len(self.stations)
        for index, (x, y, theta) in enumerate(self.stations):
            planned = (float(x), float(y), float(theta))
            pose = None
            self.say(f"station {index + 1}/{count}: drive to x={x:.3f} m, y={y:.3f} m, "
                     f"theta={math.degrees(theta):.1f} deg, then press Enter (or type "
                     "'x y theta_deg' as measured)")
            while pose is None:
                line = self._wait_line(stop, 0.2)
                if line is None:
                    self._end_early(stop)
                    return
                pose = planned if not line.strip() else parse_typed_pose(line)
                if pose is None:
                    self.say(f"{line!r}: expected Enter or three numbers 'x y theta_deg'")
            self.sink.log(STATION_EVENT, station_begin(index))
            self.say(f"station {index + 1}: measuring at ({pose[0]:.3f}, {pose[1]:.3f}, "
                     f"{math.degrees(pose[2]):.1f} deg); press Enter to leave it")

            def publish(pose: Pose = pose) -> None:
                now = host_time_ns()
                self.sink.publish(self.topic, PoseStamped.planar(now, MAP_FRAME, *pose), now)

            publish()
            line = self._wait_line(stop, 1.0 / self.rate_hz, publish)
            publish()
            self.sink.log(STATION_EVENT, station_end(index))
            if line is None:
                self._end_early(stop)
                return
        self.say("all stations done")
        self.finished.set()

    def _end_early(self, stop: threading.Event) -> None:
        if not stop.is_set():
            self.sink.log(STATION_EVENT, "operator input ended before the last station")
        self.finished.set()
