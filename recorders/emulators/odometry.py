"""An emulated odometry board (docs/protocols.md): pose lines or wheel tick lines.

``pose_at(world_time_s)`` is the robot's pose in the world. The board's frame is the world's
at its first power-up and, like a real board, where the robot stands at every later one (after
an unplug). In ticks mode the board turns the motion between two samples into wheel travel
(the heading change makes the wheels differ by ``wheel_base * dtheta``) and reports cumulative
signed 32-bit counts, from 0 at power-up.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from dflog.world.se2 import compose, inverse, wrap_angle
from recorders.drivers.odometry import BOARD_MODES, ODOMETRY_IDENTITY
from recorders.emulators.board import LineBoardEmulator
from recorders.emulators.pty import PtyPort
from recorders.protocols.lineproto import encode_sentence

PoseAt = Callable[[float], tuple[float, float, float]]


def _int32(value: float) -> int:
    return (round(value) + (1 << 31)) % (1 << 32) - (1 << 31)


class OdometryBoardEmulator(LineBoardEmulator):
    name = "odometry"

    def __init__(self, port: PtyPort, pose_at: PoseAt, *, wheel_base: float = 0.3,
                 ticks_per_metre: float = 6366.2, **options) -> None:
        super().__init__(port, **options)
        self.pose_at = pose_at
        self.wheel_base = wheel_base
        self.ticks_per_metre = ticks_per_metre
        self._origin: tuple[float, float, float] | None = None  # the world pose of its zero

    def power_up(self) -> None:
        if self._origin is None:
            self._origin = (0.0, 0.0, 0.0)
        else:
            self._origin = tuple(self.pose_at(self.world_time()))
        super().power_up()
        self._mode: str | None = None
        self._period = 0.02
        self._next = 0.0
        self._wheels = [0.0, 0.0]  # cumulative travel in ticks
        self._last: tuple[float, float, float] | None = None

    def identity(self) -> list[object]:
        return [ODOMETRY_IDENTITY, "1.0"]

    def configure(self, fields: list[str], now: float) -> bool:
        if not (fields[0] == "M" and len(fields) == 3 and fields[1] in BOARD_MODES.values()
                and fields[2].isdigit() and int(fields[2]) > 0):
            return False
        self._mode, self._period = fields[1], int(fields[2]) / 1000.0
        self._next = now
        self.reply(encode_sentence("M", "OK"))
        return True

    def stop_streaming(self) -> None:
        self._mode = None

    def _ticks(self, pose: tuple[float, float, float]) -> tuple[int, int]:
        if self._last is not None:
            x0, y0, theta0 = self._last
            dtheta = wrap_angle(pose[2] - theta0)
            middle = theta0 + dtheta / 2.0
            ds = (pose[0] - x0) * math.cos(middle) + (pose[1] - y0) * math.sin(middle)
            if abs(dtheta) > 1e-12:  # the chord of an arc is shorter than the arc
                ds *= (dtheta / 2.0) / math.sin(dtheta / 2.0)
            half = dtheta * self.wheel_base / 2.0
            self._wheels[0] += (ds - half) * self.ticks_per_metre
            self._wheels[1] += (ds + half) * self.ticks_per_metre
        self._last = pose
        return _int32(self._wheels[0]), _int32(self._wheels[1])

    def tick(self, now: float) -> float:
        if self._mode is None:
            return now + 0.05
        if now >= self._next:
            sample = self._next
            board_ms = self.timer.ms(sample) % (1 << 32)
            assert self._origin is not None
            x, y, theta = compose(inverse(self._origin), tuple(self.pose_at(
                self.world_time(sample))))
            if self._mode == "P":
                theta = wrap_angle(theta)
                frame = encode_sentence("P", board_ms, round(x * 1000), round(y * 1000),
                                        round(theta * 1000))
            else:
                frame = encode_sentence("T", board_ms, *self._ticks((x, y, theta)))
            self.stream(frame, "pose")
            self._next += self.scaled(self._period)
            if now - self._next > self.scaled(self._period):
                self._next = now
        return self._next
