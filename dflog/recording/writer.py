"""RecordingWriter: a chunked, zstd-compressed, indexed MCAP file in the ROS 2 profile.

Chunk boundaries: a chunk is closed before it would span more than one second of log time or
hold more than ``CHUNK_BYTES``, so losing the open chunk loses at most a second of data. A
writer of a log that is already complete (an importer) closes chunks at a minute of log time or
``IMPORTED_CHUNK_BYTES`` (mcap's own default): a sparse log (a scan every 3 s) would otherwise
get a chunk a message, and every reader pays per chunk, while a damaged chunk still costs at
most a minute of the log. With
``live=True`` (the session recorder) every chunk close is ``os.fsync``ed and a background
thread also closes the open chunk whenever the last sync is ``SYNC_PERIOD_S`` old in wall time,
so a crash or power cut loses well under a second. With ``live=False`` the wall clock is never
read: the same input gives the same bytes, and nothing is fsync'ed (a simulator or importer can
simply run again).

With ``record_blocks`` (by default when live) each chunk is a zstd frame with a block per
record (``compress_record_blocks``), so a chunk cut by a crash still decompresses up to its last
complete message (``dflog recover``); that costs about 9% in size and 20-30% in decompression
time over zstd's one block per 128 KiB, which the other writers (that can simply run again)
keep. Every file carries CRCs of each
chunk, of the summary and of the whole data section, which the reader checks. The records are
laid out by dflog's own ``ChunkWriter`` (``chunks.py``), so an ``mcap`` upgrade cannot change how
a recording is chunked or compressed.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import zstandard
from mcap.records import Attachment, Channel, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER

from dflog import __version__
from dflog.errors import DflogError
from dflog.recording import cdr
from dflog.recording.chunks import ChunkWriter
from dflog.recording.contract import (
    BLUEPRINT_ATTACHMENT,
    EVENTS,
    RIG_ATTACHMENT,
    RIG_METADATA,
    SESSION_METADATA,
    TF_STATIC,
)
from dflog.recording.mcap_layout import MESSAGE_PREFIX, RECORD_HEADER
from dflog.recording.messages import Log, Message
from dflog.recording.schemas import SCHEMAS
from dflog.recording.transforms import static_transforms
from dflog.world.rig import Rig

CHUNK_LOG_SPAN_NS = 1_000_000_000
CHUNK_BYTES = 4 * 1024 * 1024
IMPORTED_CHUNK_SPAN_NS = 60_000_000_000
IMPORTED_CHUNK_BYTES = 1024 * 1024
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


def compress_record_blocks(records: bytes) -> bytes:
    """One zstd frame holding ``records`` (a chunk's records) with a block boundary after each
    record: a decoder given a cut frame yields every record whose blocks are complete, where
    one block per chunk would yield nothing."""
    compressor = zstandard.ZstdCompressor(write_content_size=True).compressobj(size=len(records))
    view, at = memoryview(records), 0
    out: list[bytes] = []
    while at + RECORD_HEADER.size <= len(view):
        end = min(at + RECORD_HEADER.size + RECORD_HEADER.unpack_from(view, at)[1], len(view))
        out += (compressor.compress(view[at:end]),
                compressor.flush(zstandard.COMPRESSOBJ_FLUSH_BLOCK))
        at = end
    out += (compressor.compress(view[at:]), compressor.flush())
    return b"".join(out)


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
                 live: bool = False, rig: Rig | None = None,
                 record_blocks: bool | None = None,
                 chunk_span_ns: int = CHUNK_LOG_SPAN_NS, chunk_bytes: int = CHUNK_BYTES) -> None:
        """``rig`` is stored (as ``rig_text`` would be, unless that is given too) and its mounts
        are written on ``/tf_static`` right before the first message, unless that first
        message is a ``/tf_static`` of the caller's own. A chunk is closed before it would span
        more than ``chunk_span_ns`` of log time or hold more than ``chunk_bytes``."""
        self.path = Path(path)
        self._live = live
        self._chunk_span_ns, self._chunk_limit = chunk_span_ns, chunk_bytes
        self._record_blocks = live if record_blocks is None else record_blocks
        self._rig = rig
        if rig is not None and rig_text is None:
            rig_text = rig.to_toml()
        session_metadata = None if session is None else _string_map(session, "session")
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as error:
            raise DflogError(f"cannot create recording {self.path}: {error.strerror}") from error
        # The header names the mcap-python whose record classes serialise every record.
        self._mcap = ChunkWriter(self._file, Profile.ROS2,
                                 f"dflog/{__version__} {LIBRARY_IDENTIFIER}",
                                 compress_record_blocks if self._record_blocks else None)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._chunk_bytes = 0
        self._chunk_first_ns = self._chunk_last_ns = 0
        self._lock = threading.Lock()
        self._closed = False
        self._sync_failure: OSError | None = None
        if session_metadata is not None:
            self._mcap.metadata(Metadata(name=SESSION_METADATA, metadata=session_metadata))
        if rig_text is not None:
            self._mcap.metadata(Metadata(name=RIG_METADATA, metadata={"toml": rig_text}))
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
                    > self._chunk_span_ns or self._chunk_bytes > self._chunk_limit):
                self._close_chunk()
            if not self._chunk_bytes:
                self._chunk_first_ns = self._chunk_last_ns = log_time_ns
            self._chunk_first_ns = min(self._chunk_first_ns, log_time_ns)
            self._chunk_last_ns = max(self._chunk_last_ns, log_time_ns)
            self._chunk_bytes += len(data) + MESSAGE_PREFIX
            self._mcap.message(McapMessage(
                channel_id=channel.id, log_time=log_time_ns, data=data,
                publish_time=publish_time_ns, sequence=channel.sequence))
            channel.last_log_time_ns = log_time_ns
            channel.sequence += 1

    def event(self, log_time_ns: int, level: int, name: str, text: str) -> None:
        """Log an event on /events (``name`` says its kind, e.g. ``dflog.station``)."""
        self.write(EVENTS, Log(log_time_ns, level, name, text), log_time_ns)

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """Add a file-level metadata record (``dflog.import``: an importer's counts)."""
        with self._lock:
            self._check_writable()
            self._mcap.metadata(Metadata(name=name, metadata=_string_map(values, name)))

    def attach(self, name: str, data: bytes, media_type: str) -> None:
        """Add a file-level attachment (timestamped with the wall clock only when live)."""
        stamp = time.time_ns() if self._live else 0
        with self._lock:
            self._check_writable()
            self._mcap.attachment(Attachment(
                create_time=stamp, log_time=stamp, name=name, media_type=media_type, data=data))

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
        # ids count from 1 in order of first use; the definitions go into the open chunk, so
        # a reader of that chunk alone (a recovery, a follower) finds them there
        if schema_name not in self._schemas:
            schema_id = self._schemas[schema_name] = len(self._schemas) + 1
            self._mcap.schema(Schema(
                id=schema_id, data=SCHEMAS[schema_name].encode("utf-8"),
                encoding=SchemaEncoding.ROS2, name=schema_name), in_chunk=True)
        qos = _QOS_TRANSIENT_LOCAL if topic == TF_STATIC else _QOS_VOLATILE
        channel_id = len(self._channels) + 1
        self._mcap.channel(Channel(
            id=channel_id, topic=topic, message_encoding=MessageEncoding.CDR,
            metadata={"offered_qos_profiles": qos}, schema_id=self._schemas[schema_name]),
            in_chunk=True)
        channel = self._channels[topic] = _Channel(channel_id, schema_name)
        return channel

    def _close_chunk(self) -> None:
        self._mcap.close_chunk()
        self._file.flush()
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
