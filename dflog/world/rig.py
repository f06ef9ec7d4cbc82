"""The rig: which sensors a robot carries, where they are mounted and how they are wired.

A rig is a TOML file. Lengths are metres, angles degrees in the file (radians in code), times
seconds. Example (every key shown; ``topic`` and the ``transport`` tables are optional)::

    [rig]
    name = "paper-robot"
    base_frame = "base_link"

    [[sonar]]
    name = "s1"
    frame = "sonar_s1"
    topic = "/sonar/s1"          # default /sonar/<name>
    x = 0.0
    y = -0.2
    yaw_deg = -90.0
    beta_deg = 15.0              # half-angle of the cone, in (0, 90)
    min_range = 0.1524
    max_range = 6.4516
    [sonar.transport]            # free table for the driver: kind = "maxsonar" | "mux", ...
    kind = "mux"
    port = "/dev/ttyACM1"
    baudrate = 115200

    [sonar_firing]               # optional: default every sonar in file order, spacing 0
    order = ["s1"]
    spacing_s = 0.049            # optional (0: one time a round); the recorder needs it

    [laser]                      # optional
    name = "hokuyo"
    frame = "laser"
    topic = "/scan"              # default /scan
    x = 0.1
    y = 0.0
    yaw_deg = 0.0
    min_range = 0.02
    max_range = 5.6
    first_step = 44
    last_step = 725
    front_step = 384
    steps_per_turn = 1024
    scan_period_s = 0.028
    [laser.transport]
    port = "/dev/ttyACM0"

    [odometry]
    source = "simulated"         # "odometry" | "stations" | "fixed" | "simulated" | "imported"
    topic = "/pose"              # default /pose
    wheel_base = 0.3             # required for source = "odometry", else optional
    ticks_per_metre = 6366.2     # idem
    [odometry.transport]

    [emulation]                  # optional, passed through untouched

Every missing, unknown, mistyped or impossible key raises :class:`ConfigError` naming the source
and the key path (``sonar[3].beta_deg``, arrays counted from 0).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import tomli_w

from dflog.errors import ConfigError
from dflog.world.files import read_text
from dflog.world.robots import builtin_rig_text
from dflog.world.toml_checker import TomlChecker, parse_toml

# The topics a sensor publishes on unless the rig names another; the recording contract
# (dflog.recording.contract) takes its defaults from here.
DEFAULT_LASER_TOPIC = "/scan"
DEFAULT_POSE_TOPIC = "/pose"
SONAR_TOPIC_PREFIX = "/sonar/"


def default_sonar_topic(name: str) -> str:
    """``/sonar/<name>``, the channel of one sonar of the ring."""
    return f"{SONAR_TOPIC_PREFIX}{name}"


SONAR_TRANSPORT_KINDS = ("maxsonar", "mux")
ODOMETRY_SOURCES = ("odometry", "stations", "fixed", "simulated", "imported")


class Mount(NamedTuple):
    """A sensor's pose in the base frame: position (m) and heading ``yaw`` (rad, anticlockwise);
    an SE(2) pose as ``dflog.world.se2`` composes them."""

    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class SensorSpec:
    """What every sensor of the rig has: its name, the topic it publishes on, its frame and
    mount, the distances (m) it measures between, and its ``transport`` table (for the driver)."""

    name: str
    topic: str
    frame_id: str
    mount: Mount
    min_range: float
    max_range: float
    transport: dict[str, Any] = field(default_factory=dict, kw_only=True)


_Sensor = TypeVar("_Sensor", bound=SensorSpec)


@dataclass(frozen=True)
class SonarSpec(SensorSpec):
    """One sonar: ``beta`` is the cone half-angle (rad) of the sensor model (eq. 2-5)."""

    beta: float = field(kw_only=True)  # named: a positional float here could pass for a range

    @property
    def field_of_view(self) -> float:
        """The full cone angle 2 beta (rad), as ``sensor_msgs/Range`` carries it."""
        return 2.0 * self.beta


@dataclass(frozen=True)
class LaserSpec(SensorSpec):
    """A scanning laser in SCIP step terms: step ``front_step`` looks along the mount's yaw."""

    first_step: int
    last_step: int
    front_step: int
    steps_per_turn: int
    scan_period: float

    @property
    def angle_increment(self) -> float:
        """Angle between two steps (rad), anticlockwise."""
        return 2.0 * math.pi / self.steps_per_turn

    def step_angle(self, step: int) -> float:
        """Bearing of ``step`` in the laser frame (rad): (step - front) * 2 pi / steps_per_turn."""
        return (step - self.front_step) * self.angle_increment

    @property
    def beam_count(self) -> int:
        """Number of measured steps, first to last inclusive."""
        return self.last_step - self.first_step + 1


@dataclass(frozen=True)
class OdometrySpec:
    """Where ``/pose`` comes from; the wheel geometry matters only for source "odometry"."""

    source: str
    topic: str
    wheel_base: float | None = None
    ticks_per_metre: float | None = None
    transport: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SonarFiring:
    """The order the sonars are triggered in, one every ``spacing`` seconds (avoids crosstalk).

    ``spacing`` 0: not known, the readings came one time a round (an imported log); the
    recorder's drivers and the simulator need it > 0 (``firing_spacing``).
    """

    order: tuple[str, ...]
    spacing: float


@dataclass(frozen=True)
class Rig:
    """A robot's sensors, their mounting and wiring; see the module docstring for the file."""

    name: str
    base_frame: str
    sonars: tuple[SonarSpec, ...]
    laser: LaserSpec | None
    odometry: OdometrySpec
    firing: SonarFiring
    emulation: dict[str, Any] = field(default_factory=dict)

    def sensor_by_frame(self, frame_id: str) -> SensorSpec:
        """The sonar or laser whose frame is ``frame_id``; ConfigError if the rig has none."""
        return self._find(self.sensors, "frame_id", frame_id, "no sensor has frame")

    def sonar(self, name: str) -> SonarSpec:
        """The sonar called ``name``; ConfigError if the rig has none."""
        return self._find(self.sonars, "name", name, "no sonar named")

    def _find(self, sensors: tuple[_Sensor, ...], attribute: str, value: str,
              missing: str) -> _Sensor:
        for sensor in sensors:
            if getattr(sensor, attribute) == value:
                return sensor
        known = ", ".join(getattr(s, attribute) for s in sensors) or "none"
        raise ConfigError(f"rig {self.name!r}: {missing} {value!r} (known: {known})")

    @property
    def sensors(self) -> tuple[SensorSpec, ...]:
        """The sonars in file order, then the laser if the rig has one."""
        return (*self.sonars, *((self.laser,) if self.laser else ()))

    def to_toml(self) -> str:
        """The rig as TOML text that :func:`parse_rig` reads back to an equal ``Rig``."""
        document: dict[str, Any] = {"rig": {"name": self.name, "base_frame": self.base_frame}}
        if self.sonars:
            document["sonar"] = [_sonar_table(s) for s in self.sonars]
            document["sonar_firing"] = {"order": list(self.firing.order)}
            if self.firing.spacing > 0:
                document["sonar_firing"]["spacing_s"] = self.firing.spacing
        if self.laser is not None:
            document["laser"] = _laser_table(self.laser)
        odometry: dict[str, Any] = {"source": self.odometry.source, "topic": self.odometry.topic}
        if self.odometry.wheel_base is not None:
            odometry["wheel_base"] = self.odometry.wheel_base
        if self.odometry.ticks_per_metre is not None:
            odometry["ticks_per_metre"] = self.odometry.ticks_per_metre
        if self.odometry.transport:
            odometry["transport"] = dict(self.odometry.transport)
        document["odometry"] = odometry
        if self.emulation:
            document["emulation"] = dict(self.emulation)
        return tomli_w.dumps(document)


def firing_spacing(rig: Rig, what: str) -> float:
    """The rig's firing spacing (s) for ``what`` ("the MaxSonar driver", ...), refused by name
    when the rig does not give one."""
    if rig.sonars and rig.firing.spacing <= 0:
        raise ConfigError(f"rig {rig.name!r}: [sonar_firing] spacing_s is not given (0): "
                          f"{what} needs the time between two triggers")
    return rig.firing.spacing


def load_rig(path: str | os.PathLike[str]) -> Rig:
    """Read and validate a rig file, or a built-in rig by name (``pioneer-3dx``; ``dflog rigs``
    lists them). A value is a name when it names no existing file and has neither a folder nor
    a suffix, so a file always wins and ``my-robot.toml`` is never taken for a name."""
    path = Path(path)
    if len(path.parts) == 1 and not path.suffix and not path.exists():
        return parse_rig(builtin_rig_text(path.name), source=f"built-in rig {path.name}")
    return parse_rig(read_text(path, "rig file"), source=str(path))


def parse_rig(text: str, source: str = "<rig>") -> Rig:
    """Parse and validate rig TOML text; ``source`` names it in error messages."""
    return _RigReader(source).rig(parse_toml(text, source))


def file_degrees(radians: float) -> float:
    """An angle in degrees for a file, rounded to 1e-9 deg so that the degrees written for an
    angle read from a file give back the very same radians."""
    return round(math.degrees(radians), 9)


def _mount_keys(mount: Mount) -> dict[str, float]:
    return {"x": mount.x, "y": mount.y, "yaw_deg": file_degrees(mount.yaw)}


def _sensor_table(sensor: SensorSpec, own: dict[str, Any]) -> dict[str, Any]:
    """A sensor's file table: the keys every sensor has, then its ``own``, then the transport."""
    table: dict[str, Any] = {
        "name": sensor.name, "frame": sensor.frame_id, "topic": sensor.topic,
        **_mount_keys(sensor.mount), "min_range": sensor.min_range,
        "max_range": sensor.max_range, **own}
    if sensor.transport:
        table["transport"] = dict(sensor.transport)
    return table


def _sonar_table(sonar: SonarSpec) -> dict[str, Any]:
    return _sensor_table(sonar, {"beta_deg": file_degrees(sonar.beta)})


def _laser_table(laser: LaserSpec) -> dict[str, Any]:
    return _sensor_table(laser, {
        "first_step": laser.first_step, "last_step": laser.last_step,
        "front_step": laser.front_step, "steps_per_turn": laser.steps_per_turn,
        "scan_period_s": laser.scan_period})


class _RigReader(TomlChecker):
    """Validates a parsed TOML document into a Rig."""

    def transport(self, table: dict[str, Any], path: str,
                  kinds: tuple[str, ...] | None = None) -> dict[str, Any]:
        if "transport" not in table:
            return {}
        transport = self.table(table, "transport", f"{path}.transport")
        where = f"{path}.transport"
        if "port" in transport:
            self.string(transport, "port", where)
        if "baudrate" in transport and (isinstance(transport["baudrate"], bool) or not isinstance(
                transport["baudrate"], int) or transport["baudrate"] <= 0):
            raise self.fail(f"{where}.baudrate",
                            f"expected a positive integer, got {transport['baudrate']!r}")
        if kinds is not None and "kind" in transport:
            self.choice(transport, "kind", where, kinds)
        for key, value in transport.items():  # the drivers' own keys: no rate or period is NaN
            if isinstance(value, float):
                self.number(transport, key, where)
        if "rate_hz" in transport:
            self.positive(transport, "rate_hz", where)
        return transport

    def mount(self, table: dict[str, Any], path: str) -> Mount:
        return Mount(self.number(table, "x", path), self.number(table, "y", path),
                     math.radians(self.number(table, "yaw_deg", path)))

    def ranges(self, table: dict[str, Any], path: str) -> tuple[float, float]:
        low = self.number(table, "min_range", path)
        high = self.positive(table, "max_range", path)
        if low < 0:
            raise self.fail(f"{path}.min_range", f"expected a number >= 0, got {low!r}")
        if low >= high:
            raise self.fail(f"{path}.min_range",
                            f"{low!r} must be below max_range {high!r}")
        return low, high

    def sonar(self, table: dict[str, Any], path: str) -> SonarSpec:
        self.check_keys(table, path, {"name", "frame", "x", "y", "yaw_deg", "beta_deg",
                                      "min_range", "max_range"}, {"topic", "transport"})
        name = self.string(table, "name", path)
        beta_deg = self.number(table, "beta_deg", path)
        if not 0.0 < beta_deg < 90.0:
            raise self.fail(f"{path}.beta_deg",
                            f"expected a half-angle in (0, 90) degrees, got {beta_deg!r}")
        low, high = self.ranges(table, path)
        return SonarSpec(
            name=name,
            topic=(self.string(table, "topic", path) if "topic" in table
                   else default_sonar_topic(name)),
            frame_id=self.string(table, "frame", path), mount=self.mount(table, path),
            beta=math.radians(beta_deg), min_range=low, max_range=high,
            transport=self.transport(table, path, SONAR_TRANSPORT_KINDS))

    def laser(self, table: dict[str, Any]) -> LaserSpec:
        path = "laser"
        self.check_keys(table, path, {"name", "frame", "x", "y", "yaw_deg", "min_range",
                                      "max_range", "first_step", "last_step", "front_step",
                                      "steps_per_turn", "scan_period_s"},
                        {"topic", "transport"})
        low, high = self.ranges(table, path)
        first, last = (self.integer(table, k, path) for k in ("first_step", "last_step"))
        front = self.integer(table, "front_step", path)
        steps = self.integer(table, "steps_per_turn", path)
        if first > last:
            raise self.fail("laser.first_step", f"{first} must not exceed last_step {last}")
        if steps == 0 or last >= steps + first:
            raise self.fail("laser.steps_per_turn",
                            f"{steps} must exceed the scanned span {first}..{last}")
        return LaserSpec(
            name=self.string(table, "name", path),
            topic=self.string(table, "topic", path) if "topic" in table else DEFAULT_LASER_TOPIC,
            frame_id=self.string(table, "frame", path), mount=self.mount(table, path),
            min_range=low, max_range=high, first_step=first, last_step=last, front_step=front,
            steps_per_turn=steps, scan_period=self.positive(table, "scan_period_s", path),
            transport=self.transport(table, path))

    def odometry(self, table: dict[str, Any]) -> OdometrySpec:
        path = "odometry"
        self.check_keys(table, path, {"source"},
                        {"topic", "wheel_base", "ticks_per_metre", "transport"})
        source = self.choice(table, "source", path, ODOMETRY_SOURCES)
        geometry: dict[str, float | None] = {}
        for key in ("wheel_base", "ticks_per_metre"):
            if key in table:
                geometry[key] = self.positive(table, key, path)
            elif source == "odometry":
                raise self.fail(f"odometry.{key}", 'missing key (required for source "odometry")')
            else:
                geometry[key] = None
        return OdometrySpec(
            source=source,
            topic=self.string(table, "topic", path) if "topic" in table else DEFAULT_POSE_TOPIC,
            transport=self.transport(table, path), **geometry)

    def firing(self, document: dict[str, Any], sonars: tuple[SonarSpec, ...]) -> SonarFiring:
        if not sonars:
            if "sonar_firing" in document:
                raise self.fail("sonar_firing", "given but the rig has no [[sonar]]")
            return SonarFiring(order=(), spacing=0.0)
        if "sonar_firing" not in document:  # a log with one time a round: in file order
            return SonarFiring(order=tuple(s.name for s in sonars), spacing=0.0)
        table = self.table(document, "sonar_firing", "sonar_firing")
        self.check_keys(table, "sonar_firing", {"order"}, {"spacing_s"})
        order = table["order"]
        if not isinstance(order, list) or not all(isinstance(n, str) for n in order):
            raise self.fail("sonar_firing.order", f"expected a list of sonar names, got {order!r}")
        names = [s.name for s in sonars]
        for index, name in enumerate(order):
            if name not in names:
                raise self.fail(f"sonar_firing.order[{index}]",
                                f"unknown sonar {name!r} (known: {', '.join(names)})")
            if name in order[:index]:
                raise self.fail(f"sonar_firing.order[{index}]", f"sonar {name!r} named twice")
        if len(order) != len(names):
            missing = ", ".join(n for n in names if n not in order)
            raise self.fail("sonar_firing.order", f"does not fire sonar(s) {missing}")
        spacing = self.number(table, "spacing_s", "sonar_firing") if "spacing_s" in table \
            else 0.0
        if spacing < 0:
            raise self.fail("sonar_firing.spacing_s", f"expected a number >= 0, got {spacing!r}")
        return SonarFiring(order=tuple(order), spacing=spacing)

    def rig(self, document: dict[str, Any]) -> Rig:
        self.check_keys(document, "", {"rig", "odometry"},
                        {"sonar", "sonar_firing", "laser", "emulation"})
        head = self.table(document, "rig", "rig")
        self.check_keys(head, "rig", {"name", "base_frame"})
        sonar_tables = self.tables(document, "sonar")
        sonars = tuple(self.sonar(t, f"sonar[{i}]") for i, t in enumerate(sonar_tables))
        laser = self.laser(self.table(document, "laser", "laser")) if "laser" in document else None
        base_frame = self.string(head, "base_frame", "rig")
        self.check_unique(sonars, laser, base_frame)
        emulation = self.table(document, "emulation", "emulation") if "emulation" in document \
            else {}
        return Rig(name=self.string(head, "name", "rig"), base_frame=base_frame, sonars=sonars,
                   laser=laser, odometry=self.odometry(self.table(document, "odometry",
                                                                  "odometry")),
                   firing=self.firing(document, sonars), emulation=emulation)

    def check_unique(self, sonars: tuple[SonarSpec, ...], laser: LaserSpec | None,
                     base_frame: str) -> None:
        named = [(f"sonar[{i}]", s) for i, s in enumerate(sonars)]
        if laser is not None:
            named.append(("laser", laser))
        for attribute, key in (("name", "name"), ("frame_id", "frame"), ("topic", "topic")):
            seen: dict[str, str] = {}
            if attribute == "frame_id":
                seen[base_frame] = "rig.base_frame"
            for path, sensor in named:
                value = getattr(sensor, attribute)
                if value in seen:
                    raise self.fail(f"{path}.{key}",
                                    f"{value!r} is already used by {seen[value]}")
                seen[value] = path
