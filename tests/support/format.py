"""Shared test helpers for the recording format: mcap_ros2 as the oracle, sample messages."""

from __future__ import annotations

import functools
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

from dflog.recording import messages
from dflog.recording.messages import INFO, WARN, Message
from dflog.recording.schemas import SCHEMAS
from dflog.recording.writer import RecordingWriter
from dflog.world.blueprint import load_blueprint

NS = 1_000_000_000
REPO = Path(__file__).resolve().parents[2]
RIG_TEXT = (REPO / "recorders" / "rigs" / "paper-robot.toml").read_text(encoding="utf-8")
T0 = 1_700_000_000 * NS
SCAN_NS = 28_000_000


@functools.cache
def oracle_encoder(type_name: str) -> Any:
    return serialize_dynamic(type_name, SCHEMAS[type_name])[type_name]


@functools.cache
def oracle_decoder(type_name: str) -> Any:
    return generate_dynamic(type_name, SCHEMAS[type_name])[type_name]


def _header(stamp_ns: int, frame_id: str) -> dict:
    sec, nanosec = divmod(stamp_ns, NS)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame_id}


def _pose(x: float, y: float, z: float, qx: float, qy: float, qz: float, qw: float) -> dict:
    return {"position": {"x": x, "y": y, "z": z},
            "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}


def to_ros(msg: Message) -> dict:
    """The nested-dict form of a message that mcap_ros2's serializer takes."""
    if isinstance(msg, messages.Range):
        return {"header": _header(msg.stamp_ns, msg.frame_id),
                "radiation_type": msg.radiation_type, "field_of_view": msg.field_of_view,
                "min_range": msg.min_range, "max_range": msg.max_range, "range": msg.range}
    if isinstance(msg, messages.LaserScan):
        return {"header": _header(msg.stamp_ns, msg.frame_id), "angle_min": msg.angle_min,
                "angle_max": msg.angle_max, "angle_increment": msg.angle_increment,
                "time_increment": msg.time_increment, "scan_time": msg.scan_time,
                "range_min": msg.range_min, "range_max": msg.range_max,
                "ranges": np.asarray(msg.ranges, np.float32).tolist(),
                "intensities": np.asarray(msg.intensities, np.float32).tolist()}
    if isinstance(msg, messages.PoseStamped):
        return {"header": _header(msg.stamp_ns, msg.frame_id),
                "pose": _pose(msg.x, msg.y, msg.z, msg.qx, msg.qy, msg.qz, msg.qw)}
    if isinstance(msg, messages.TFMessage):
        return {"transforms": [
            {"header": _header(t.stamp_ns, t.frame_id), "child_frame_id": t.child_frame_id,
             "transform": {"translation": {"x": t.x, "y": t.y, "z": t.z},
                           "rotation": {"x": t.qx, "y": t.qy, "z": t.qz, "w": t.qw}}}
            for t in msg.transforms]}
    if isinstance(msg, messages.OccupancyGrid):
        return {"header": _header(msg.stamp_ns, msg.frame_id),
                "info": {"map_load_time": _header(msg.map_load_time_ns, "")["stamp"],
                         "resolution": msg.resolution, "width": msg.width, "height": msg.height,
                         "origin": _pose(msg.origin_x, msg.origin_y, msg.origin_z, msg.origin_qx,
                                         msg.origin_qy, msg.origin_qz, msg.origin_qw)},
                "data": np.asarray(msg.data, np.int8).tolist()}
    if isinstance(msg, messages.Log):
        return {"stamp": _header(msg.stamp_ns, "")["stamp"], "level": msg.level,
                "name": msg.name, "msg": msg.msg, "file": msg.file,
                "function": msg.function, "line": msg.line}
    raise TypeError(type(msg))


def _ns(stamp: SimpleNamespace) -> int:
    return stamp.sec * NS + stamp.nanosec


def _f32(values: list[float]) -> np.ndarray:
    return np.asarray(values, dtype=np.float32)


def from_ros(type_name: str, ros: SimpleNamespace) -> Message:
    """A message from mcap_ros2's decoded form (inverse of ``to_ros``)."""
    if type_name == messages.Range.TYPE:
        return messages.Range(_ns(ros.header.stamp), ros.header.frame_id, ros.radiation_type,
                              ros.field_of_view, ros.min_range, ros.max_range, ros.range)
    if type_name == messages.LaserScan.TYPE:
        return messages.LaserScan(_ns(ros.header.stamp), ros.header.frame_id, ros.angle_min,
                                  ros.angle_max, ros.angle_increment, ros.time_increment,
                                  ros.scan_time, ros.range_min, ros.range_max, _f32(ros.ranges),
                                  _f32(ros.intensities))
    if type_name == messages.PoseStamped.TYPE:
        p, q = ros.pose.position, ros.pose.orientation
        return messages.PoseStamped(_ns(ros.header.stamp), ros.header.frame_id, p.x, p.y, p.z,
                                    q.x, q.y, q.z, q.w)
    if type_name == messages.TFMessage.TYPE:
        return messages.TFMessage([
            messages.TransformStamped(_ns(t.header.stamp), t.header.frame_id, t.child_frame_id,
                                      t.transform.translation.x, t.transform.translation.y,
                                      t.transform.translation.z, t.transform.rotation.x,
                                      t.transform.rotation.y, t.transform.rotation.z,
                                      t.transform.rotation.w)
            for t in ros.transforms])
    if type_name == messages.OccupancyGrid.TYPE:
        i = ros.info
        p, q = i.origin.position, i.origin.orientation
        return messages.OccupancyGrid(_ns(ros.header.stamp), ros.header.frame_id,
                                      _ns(i.map_load_time), i.resolution, i.width, i.height,
                                      p.x, p.y, p.z, q.x, q.y, q.z, q.w,
                                      np.asarray(ros.data, np.int8))
    if type_name == messages.Log.TYPE:
        return messages.Log(_ns(ros.stamp), ros.level, ros.name, ros.msg, ros.file,
                            ros.function, ros.line)
    raise TypeError(type_name)


def canonical(msg: Message) -> Any:
    """A comparable form of a message: floats and arrays by their bits, so NaN equals NaN."""
    def value(v: Any) -> Any:
        if isinstance(v, np.ndarray):
            return (str(v.dtype), v.tobytes())
        if isinstance(v, float):
            return np.float64(v).tobytes()
        if isinstance(v, list):
            return [canonical(item) for item in v]
        return v
    return (type(msg).__name__, {k: value(v) for k, v in vars(msg).items()})


def scan(stamp_ns: int, beams: int = 683, seed: int = 0,
         frame_id: str = "laser") -> messages.LaserScan:
    """A Hokuyo-like scan: 240 degrees, some invalid steps as NaN and +inf."""
    rng = np.random.default_rng(seed)
    ranges = rng.uniform(0.02, 5.6, beams).astype(np.float32)
    ranges[rng.random(beams) < 0.05] = np.nan
    ranges[rng.random(beams) < 0.03] = np.inf
    increment = 2 * np.pi / 1024
    fields = np.array([-(beams - 1) / 2 * increment, (beams - 1) / 2 * increment, increment,
                       0.028 / 1024, 0.028, 0.02, 5.6], np.float32)  # as a round trip gives
    return messages.LaserScan(stamp_ns, frame_id, *fields.tolist(), ranges=ranges)


def sonar(stamp_ns: int, name: str = "s1", distance: float = 1.5) -> messages.Range:
    return messages.Range(stamp_ns, f"sonar_{name}", 0, float(np.float32(0.35)),
                          float(np.float32(0.15)), float(np.float32(6.45)),
                          float(np.float32(distance)))


def pose(stamp_ns: int, x: float, y: float, theta: float) -> messages.PoseStamped:
    return messages.PoseStamped.planar(stamp_ns, "map", x, y, theta)


def write_sample(path: Path) -> list[tuple[str, int, object]]:
    """3.5 s of every channel type; returns what was written as (topic, log time, message)."""
    written = []
    blueprint = load_blueprint(REPO / "recordings" / "env1" / "blueprint.toml")
    with RecordingWriter(path, session={"environment": "env1", "operator": "ana"},
                         rig_text=RIG_TEXT, blueprint=blueprint) as writer:
        def put(topic: str, message: object, log_time: int) -> None:
            writer.write(topic, message, log_time)
            written.append((topic, log_time, message))

        put("/tf_static", messages.TFMessage([
            messages.TransformStamped(T0, "base_link", "laser", x=0.1),
            messages.TransformStamped(T0, "base_link", "sonar_s1", y=-0.2, qz=-0.7071, qw=0.7071),
        ]), T0)
        for k in range(125):  # 3.5 s of scans at 28 ms, each logged 2 ms after its stamp
            stamp = T0 + k * SCAN_NS
            put("/scan", scan(stamp, beams=40, seed=k), stamp + 2_000_000)
            if k % 5 == 0:
                put("/sonar/s1", sonar(stamp + 1_000_000, "s1", 1.0 + k / 100), stamp + 3_000_000)
                put("/sonar/s2", sonar(stamp, "s2", 2.0 + k / 100), stamp + 4_000_000)
                put("/pose", pose(stamp, k / 10, -k / 20, k / 50), stamp + 5_000_000)
        writer.event(T0 + 10**9, INFO, "dflog.station", "begin 0")
        written.append(("/events", T0 + 10**9, None))
        writer.event(T0 + 2 * 10**9, WARN, "dflog.driver.laser", "checksum error")
        written.append(("/events", T0 + 2 * 10**9, None))
        grid = messages.OccupancyGrid(T0, "map", T0, 0.0625, 3, 2, -1.0, -2.0, 0.0,
                                      0.0, 0.0, 0.0, 1.0,
                                      np.array([-1, 0, 100, 50, 0, -1], np.int8))
        put("/grid/sonar", grid, T0 + 3 * 10**9)
    return written
