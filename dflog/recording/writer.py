"""RecordingWriter: a chunked, zstd-compressed, indexed MCAP file in the ROS 2 profile.

Chunk boundaries: a chunk is closed before it would span more than one second of log time or
hold more than ``CHUNK_BYTES``, so losing the open chunk loses at most a second of data. With
``live=True`` (the session recorder) every chunk close is ``os.fsync``ed and a background
thread also closes the open chunk whenever the last sync is ``SYNC_PERIOD_S`` old in wall time,
so a crash or power cut loses well under a second. With ``live=False`` the wall clock is never
read: the same input gives the same bytes, and nothing is fsync'ed (a simulator or importer can
simply run again).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as McapWriter

from dflog import __version__
from dflog.errors import DflogError
from dflog.recording import cdr
from dflog.recording.contract import (
    BLUEPRINT_ATTACHMENT,
    EVENTS,
    RIG_ATTACHMENT,
    RIG_METADATA,
    SESSION_METADATA,
    TF_STATIC,
)
from dflog.recording.mcap_layout import MESSAGE_PREFIX
from dflog.recording.messages import Log, Message
from dflog.recording.schemas import SCHEMAS
from dflog.recording.transforms import static_transforms
from dflog.world.rig import Rig

CHUNK_LOG_SPAN_NS = 1_000_000_000
CHUNK_BYTES = 4 * 1024 * 1024
SYNC_PERIOD_S = 0.5  # live: wall time between syncs while messages are pending

TOML_MEDIA_TYPE = "application/toml"


def _offered_qos(durability: int) -> str:
    """The ``offered_qos_profiles`` YAML rosbag2 (Humble) writes: reliable, infinite durations.

    ``durability`` 1 is transient_local (latched, as /tf_static is offered), 2 volatile.
    """
    infinite = "    sec: 9223372036\n    nsec: 854775807\n"
    return ("- history: 3\n  depth: 0\n  reliability: 1\n"
            f"  durability: {durability}\n"
            f"  deadline:\n{infinite}  lifespan:\n{infinite}  liveliness: 1\n"
            f"  liveliness_lease_duration:\n{infinite}  avoid_ros_namespace_conventions: false")


_QOS_VOLATILE = _offered_qos(2)
_QOS_TRANSIENT_LOCAL = _offered_qos(1)


class HasToml(Protocol):
    """Anything that serialises itself as TOML (a ``dflog.world.blueprint.Blueprint``)."""

    def to_toml(self) -> str: ...


@dataclass
class _Channel:
    id: int
    schema_name: str
    last_log_time_ns: int = 0
    sequence: int = 0


class RecordingWriter:
    """Writes one recording; use as a context manager (the file is finished on exit)."""

    def __init__(self, path: str | os.PathLike[str], session: Mapping[str, str] | None = None,
                 rig_text: str | None = None, blueprint: HasToml | None = None,
                 live: bool = False, rig: Rig | None = None) -> None:
        """``rig`` is stored (as ``rig_text`` would be, unless that is given too) and its mounts
        are written on ``/tf_static`` right before the first message, unless that first
        message is a ``/tf_static`` of the caller's own."""
        self.path = Path(path)
        self._live = live
        self._rig = rig
        if rig is not None and rig_text is None:
            rig_text = rig.to_toml()
        session_metadata = None if session is None else _string_map(session, "session")
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as error:
            raise DflogError(f"cannot create recording {self.path}: {error.strerror}") from error
        # Chunks are closed here (by log-time span and size), never by mcap's own size limit.
        self._mcap = McapWriter(self._file, chunk_size=2**62, compression=CompressionType.ZSTD)
        self._mcap.start(profile=Profile.ROS2,
                         library=f"dflog/{__version__} {LIBRARY_IDENTIFIER}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._chunk_bytes = 0
        self._chunk_first_ns = self._chunk_last_ns = 0
        self._lock = threading.Lock()
        self._closed = False
        self._sync_failure: OSError | None = None
        if session_metadata is not None:
            self._mcap.add_metadata(SESSION_METADATA, session_metadata)
        if rig_text is not None:
            self._mcap.add_metadata(RIG_METADATA, {"toml": rig_text})
            self.attach(RIG_ATTACHMENT, rig_text.encode("utf-8"), TOML_MEDIA_TYPE)
        if blueprint is not None:
            self.attach(BLUEPRINT_ATTACHMENT, blueprint.to_toml().encode("utf-8"),
                        TOML_MEDIA_TYPE)
        self._last_sync = 0.0
        if live:
            self._close_chunk()  # the header, metadata and attachments reach the disk first
            self._stop_syncing = threading.Event()
            self._syncer = threading.Thread(target=self._sync_periodically, daemon=True,
                                            name=f"sync {self.path.name}")
            self._syncer.start()

    def write(self, topic: str, message: Message, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append ``message`` on ``topic`` (the channel is made on first use).

        ``publish_time_ns`` defaults to the message's header stamp (else ``log_time_ns``).
        """
        if self._rig is not None:  # the rig's mounts come first
            rig, self._rig = self._rig, None
            if topic != TF_STATIC:
                self.write(TF_STATIC, static_transforms(rig, log_time_ns), log_time_ns)
        data = cdr.encode(message)
        if publish_time_ns is None:
            publish_time_ns = getattr(message, "stamp_ns", log_time_ns)
        if log_time_ns < 0 or publish_time_ns < 0:
            raise DflogError(f"{topic}: times must be ns since the Unix epoch, got log time "
                             f"{log_time_ns} and publish time {publish_time_ns}")
        with self._lock:
            self._check_writable()
            channel = self._channels.get(topic) or self._add_channel(topic, message.TYPE)
            if channel.schema_name != message.TYPE:
                raise DflogError(f"{topic} carries {channel.schema_name}, got a {message.TYPE}")
            if log_time_ns < channel.last_log_time_ns:
                raise DflogError(f"{topic}: log time {log_time_ns} ns goes backwards (the "
                                 f"previous message was logged at {channel.last_log_time_ns} "
                                 "ns); log times must not decrease on a channel")
            if self._chunk_bytes and (
                    max(self._chunk_last_ns, log_time_ns) - min(self._chunk_first_ns, log_time_ns)
                    > CHUNK_LOG_SPAN_NS or self._chunk_bytes > CHUNK_BYTES):
                self._close_chunk()
            if not self._chunk_bytes:
                self._chunk_first_ns = self._chunk_last_ns = log_time_ns
            self._chunk_first_ns = min(self._chunk_first_ns, log_time_ns)
            self._chunk_last_ns = max(self._chunk_last_ns, log_time_ns)
            self._chunk_bytes += len(data) + MESSAGE_PREFIX
            self._mcap.add_message(channel.id, log_time_ns, data, publish_time_ns,
                                   channel.sequence)
            channel.last_log_time_ns = log_time_ns
            channel.sequence += 1

    def event(self, log_time_ns: int, level: int, name: str, text: str) -> None:
        """Log an event on /events (``name`` says its kind, e.g. ``dflog.station``)."""
        self.write(EVENTS, Log(log_time_ns, level, name, text), log_time_ns)

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """Add a file-level metadata record (``dflog.import``: an importer's counts)."""
        with self._lock:
            self._check_writable()
            self._mcap.add_metadata(name, _string_map(values, name))

    def attach(self, name: str, data: bytes, media_type: str) -> None:
        """Add a file-level attachment (timestamped with the wall clock only when live)."""
        stamp = time.time_ns() if self._live else 0
        with self._lock:
            self._check_writable()
            self._mcap.add_attachment(stamp, stamp, name, media_type, data)

    def close(self) -> None:
        """Write the summary and footer and close the file (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        if self._live:
            self._stop_syncing.set()
            self._syncer.join()
        try:
            self._mcap.finish()
            self._file.flush()
            if self._live:
                os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _check_writable(self) -> None:
        if self._closed:
            raise DflogError(f"{self.path}: the recording is already closed")
        if self._sync_failure is not None:
            raise DflogError(f"{self.path}: writing to disk failed: "
                             f"{self._sync_failure.strerror}") from self._sync_failure

    def _add_channel(self, topic: str, schema_name: str) -> _Channel:
        if schema_name not in self._schemas:
            self._schemas[schema_name] = self._mcap.register_schema(
                schema_name, SchemaEncoding.ROS2, SCHEMAS[schema_name].encode("utf-8"))
        qos = _QOS_TRANSIENT_LOCAL if topic == TF_STATIC else _QOS_VOLATILE
        channel_id = self._mcap.register_channel(topic, MessageEncoding.CDR,
                                                 self._schemas[schema_name],
                                                 {"offered_qos_profiles": qos})
        channel = self._channels[topic] = _Channel(channel_id, schema_name)
        return channel

    def _close_chunk(self) -> None:
        self._mcap.flush()
        self._chunk_bytes = 0
        if self._live:
            os.fsync(self._file.fileno())
            self._last_sync = time.monotonic()

    def _sync_periodically(self) -> None:
        while not self._stop_syncing.wait(SYNC_PERIOD_S / 4):
            with self._lock:
                if (self._chunk_bytes and self._sync_failure is None
                        and time.monotonic() - self._last_sync >= SYNC_PERIOD_S):
                    try:
                        self._close_chunk()
                    except OSError as error:
                        self._sync_failure = error


def _string_map(values: Mapping[str, str], what: str) -> dict[str, str]:
    bad = [key for key, value in values.items()
           if not isinstance(key, str) or not isinstance(value, str)]
    if bad:
        raise DflogError(f"{what} metadata must map strings to strings; keys {bad} do not")
    return dict(values)


@contextmanager
def output_file(path: Path, force: bool) -> Iterator[Path]:
    """A temporary path beside ``path`` that becomes ``path`` only when the block succeeds, so
    a failed or interrupted run never leaves a half-written file under the requested name.

    An existing ``path`` is replaced only with ``force``.
    """
    if path.is_dir():
        raise DflogError(f"{path}: the output is a folder, expected a file name")
    if path.exists() and not force:
        raise DflogError(f"{path}: the output exists; pass --force to replace it")
    if not path.parent.is_dir():
        raise DflogError(f"{path}: the output's folder {path.parent} does not exist")
    partial = path.with_name(path.name + ".partial")
    try:
        yield partial
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
