"""The devices a session can record, one registration each: a new device is its driver (a
``Driver``, ``recorders.drivers.sink``) plus one ``register_laser`` or ``register_pose_source``
call here, keyed by what the rig file says (``[laser.transport] kind``, ``[odometry] source``).

The sonar ring is wired by ``recorders.drivers.maxsonar.open_ring`` (direct MaxSonars or the
multiplexer board, ``[sonar.transport] kind``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dflog.errors import ConfigError, DflogError
from dflog.world.rig import LaserSpec, OdometrySpec
from recorders.drivers.odometry import (
    FixedPose,
    OdometryBoard,
    StationsPrompt,
    StdinLines,
    load_stations,
)
from recorders.drivers.scip2 import Scip2Laser
from recorders.drivers.sink import Driver, Sink


@dataclass(frozen=True)
class DeviceContext:
    """What opening a device may need besides its rig section: where its output goes, the
    emulators' port aliases, the stop-and-go stations file, and how to talk to the operator."""

    sink: Sink
    aliases: dict[str, str]
    stations: Path | None
    say: Callable[[str], None]

    def port(self, transport: dict[str, Any], key_path: str) -> str:
        """The transport's serial port (an emulator's alias resolved)."""
        if "port" not in transport:
            raise DflogError(f"{key_path}.port: missing (the serial port of the device)")
        return self.aliases.get(transport["port"], transport["port"])


LaserDriver = Callable[[LaserSpec, DeviceContext], Driver]
PoseSource = Callable[[OdometrySpec, DeviceContext], Driver]

DEFAULT_LASER_KIND = "scip2"
LASER_DRIVERS: dict[str, LaserDriver] = {}
POSE_SOURCES: dict[str, PoseSource] = {}


def register_laser(kind: str, driver: LaserDriver) -> LaserDriver:
    """A laser driver for ``[laser.transport] kind = KIND``."""
    if kind in LASER_DRIVERS:
        raise ValueError(f"laser kind {kind!r} is registered already")
    LASER_DRIVERS[kind] = driver
    return driver


def register_pose_source(source: str, driver: PoseSource) -> PoseSource:
    """A pose source for ``[odometry] source = SOURCE``."""
    if source in POSE_SOURCES:
        raise ValueError(f"pose source {source!r} is registered already")
    POSE_SOURCES[source] = driver
    return driver


def open_laser(spec: LaserSpec, context: DeviceContext) -> Driver:
    """The driver of the rig's laser, by its transport's ``kind`` (default scip2)."""
    kind = spec.transport.get("kind", DEFAULT_LASER_KIND)
    if kind not in LASER_DRIVERS:
        raise ConfigError(f"laser.transport.kind {kind!r}: expected one of "
                          f"{', '.join(sorted(LASER_DRIVERS))}")
    return LASER_DRIVERS[kind](spec, context)


def open_pose_source(spec: OdometrySpec, context: DeviceContext) -> Driver:
    """The rig's pose source: the stations prompt with ``--stations``, else by ``source``."""
    source = "stations" if context.stations is not None else spec.source
    if source not in POSE_SOURCES:
        raise DflogError(f'odometry.source = "{source}" is the simulator\'s; a recording needs '
                         f"one of {', '.join(repr(s) for s in sorted(POSE_SOURCES))}")
    return POSE_SOURCES[source](spec, context)


def _scip2(spec: LaserSpec, context: DeviceContext) -> Driver:
    return Scip2Laser(spec, context.sink, context.port(spec.transport, "laser.transport"),
                      baudrate=int(spec.transport.get("baudrate", 115200)))


def _stations(spec: OdometrySpec, context: DeviceContext) -> Driver:
    if context.stations is None:
        raise DflogError('odometry.source is "stations": give the planned stations with '
                         "--stations FILE")
    return StationsPrompt(load_stations(context.stations), context.sink, spec.topic,
                          answer=StdinLines(), say=context.say)


register_laser(DEFAULT_LASER_KIND, _scip2)
register_pose_source("odometry", lambda spec, context: OdometryBoard(
    spec, context.sink, context.port(spec.transport, "odometry.transport")))
register_pose_source("fixed", lambda spec, context: FixedPose(spec, context.sink))
register_pose_source("stations", _stations)
