"""Columnar access to a recording: numpy arrays and polars frames, streamed chunk by chunk.

The reader uses the file's summary (chunk indexes) and each chunk's message indexes: a topic or
a time range only reads and decompresses the chunks that hold it, and only the selected
messages are decoded. Chunks are parsed here rather than through ``mcap``'s per-message record
objects, which cost more than decoding a scan's ranges with numpy.

Time ranges select by ``log_time``: ``start_ns <= log_time < end_ns``.

Integrity: opening checks the whole file once. The summary CRC always; then the data section
CRC over every byte before the summary when the file has one (dflog's writer computes it; one
pass at about 2 GB/s), else every chunk against its CRC and each message index entry against
the record it points at (channel and log time). A flipped byte is an error (``RecordingError``
naming the corrupt chunk's offset and time range), never a wrong value; queries then trust the
file as it was opened.
"""

from __future__ import annotations

import functools
import heapq
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO, TypeVar

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, AttachmentIndex, Channel, ChunkIndex, Metadata, MetadataIndex
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from dflog.errors import DflogError, RecordingError
from dflog.recording import cdr
from dflog.recording.contract import (
    BLUEPRINT_ATTACHMENT,
    EVENTS,
    POSE,
    RIG_METADATA,
    SCAN,
    SESSION_METADATA,
    TF_STATIC,
)
from dflog.recording.mcap_layout import MAGIC, MESSAGE_PREFIX, RECORD_HEADER, check_magic
from dflog.recording.messages import (
    LaserScan,
    Log,
    Message,
    PoseStamped,
    Range,
    TFMessage,
    TransformStamped,
    quaternions_to_yaws,
)
from dflog.recording.schemas import same_type
from dflog.world.files import check_regular

if TYPE_CHECKING:
    import polars as pl

    from dflog.world.blueprint import Blueprint
    from dflog.world.rig import Rig

_FOOTER = struct.Struct("<BQQQI")  # opcode, record length, summary start, offsets start, crc
_CHUNK_HEADER = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_UINT64 = struct.Struct("<Q")
_UINT32 = struct.Struct("<I")
_DATA_END = struct.Struct("<BQI")  # opcode, record length, data section crc
_Record = TypeVar("_Record", Metadata, Attachment)


class CorruptRecordingError(RecordingError):
    """Bytes of a recording that are not what was written (a CRC or an index disagrees)."""


class CorruptChunkError(CorruptRecordingError):
    """A chunk whose bytes are not what was written: where it lies and what it spanned."""

    def __init__(self, message: str, offset: int, start_ns: int, end_ns: int) -> None:
        super().__init__(message)
        self.offset, self.start_ns, self.end_ns = offset, start_ns, end_ns


@dataclass(frozen=True)
class ChannelInfo:
    """One channel: message count and the log times of its first and last message."""

    topic: str
    schema_name: str
    message_count: int
    start_ns: int | None  # None when the channel has no messages
    end_ns: int | None


@dataclass(frozen=True, kw_only=True)
class LaserScans(cdr.ScanParameters):
    """Scans of one layout (frame, angles, beam count) as arrays: row i is scan i."""

    stamp_ns: np.ndarray  # int64[N]
    log_time_ns: np.ndarray  # int64[N]
    ranges: np.ndarray  # float32[N, B]; invalid steps NaN or +inf

    def __len__(self) -> int:
        return len(self.stamp_ns)

    def angles(self) -> np.ndarray:
        """Beam angles (rad, float64[B]) in the laser frame."""
        return self.angle_min + np.arange(self.ranges.shape[1]) * self.angle_increment


# (channel ids, log times, stamps, fields [N, count], frame ids) of fixed-layout messages
_Fixed = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]
# A table as numpy columns (name -> array of one length), polars' frames without polars
Columns = dict[str, np.ndarray]


def open_recording(path: str | os.PathLike[str], strict: bool = True) -> Recording:
    """Open a recording for reading (DflogError for a missing, non-MCAP or truncated file).

    ``strict``: a corrupt recording is a RecordingError naming its first corrupt chunk;
    otherwise (``dflog info``) what is corrupt is listed in ``problems`` and the queries read
    only the intact chunks.
    """
    return Recording(Path(path), strict)


class Recording:
    """A finished recording. Each query opens the file afresh, so nothing needs closing."""

    def __init__(self, path: Path, strict: bool = True) -> None:
        self.path = path
        self._summary, summary_start = _read_summary(path)
        self._topics = {channel.topic: channel for channel in self._summary.channels.values()}
        # chunks in file order; for one channel that is log-time order (the writer ensures it)
        self._chunks = sorted(self._summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        # what is corrupt in the file, one line each (a non-strict open goes on regardless)
        sound = _data_section_sound(path, summary_start)
        corrupt = self.corrupt_chunks() if sound is not True else []
        if sound is False and not corrupt:
            corrupt = [CorruptRecordingError(
                f"{path}: the data section fails its CRC check outside the chunks (metadata, an "
                f"attachment or a message index changed); run `dflog recover {path} FIXED.mcap` "
                "to keep the intact records")]
        self.problems: list[str] = [str(error) for error in corrupt]
        if strict and corrupt:
            if len(corrupt) > 1:
                corrupt[0].add_note(f"{len(corrupt) - 1} more chunks are corrupt")
            raise corrupt[0]
        bad = {error.offset for error in corrupt if isinstance(error, CorruptChunkError)}
        self._chunks = [c for c in self._chunks if c.chunk_start_offset not in bad]
        with self._open() as file:
            self.channels: dict[str, ChannelInfo] = {
                channel.topic: self._channel_info(file, channel.id)
                for channel in sorted(self._summary.channels.values(), key=lambda c: c.topic)}

    # --- file-level records -------------------------------------------------------------

    @functools.cached_property
    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (``dflog.rig``, ``dflog.session``, ...)."""
        with self._open() as file, self._records_read("metadata"):
            return {record.name: record.metadata
                    for record in _indexed(file, self._summary.metadata_indexes, Metadata)}

    @property
    def session(self) -> dict[str, str]:
        """The ``dflog.session`` metadata (empty when the recording has none)."""
        return dict(self.metadata.get(SESSION_METADATA, {}))

    @functools.cached_property
    def attachments(self) -> dict[str, bytes]:
        """Attachment contents by name (``rig.toml``, ``blueprint.toml``, ...)."""
        with self._open() as file, self._records_read("attachments"):
            return {record.name: record.data
                    for record in _indexed(file, self._summary.attachment_indexes, Attachment)}

    @functools.cached_property
    def rig(self) -> Rig | None:
        """The rig the session used, parsed from the ``dflog.rig`` metadata."""
        from dflog.world.rig import parse_rig

        text = self.metadata.get(RIG_METADATA, {}).get("toml")
        return None if text is None else parse_rig(text, source=f"{self.path} ({RIG_METADATA})")

    @functools.cached_property
    def blueprint(self) -> Blueprint | None:
        """The reference floor plan, parsed from the ``blueprint.toml`` attachment."""
        from dflog.world.blueprint import parse_blueprint

        data = self.attachments.get(BLUEPRINT_ATTACHMENT)
        if data is None:
            return None
        with self._records_read(f"{BLUEPRINT_ATTACHMENT} attachment"):
            text = data.decode("utf-8")
        return parse_blueprint(text, source=f"{self.path} ({BLUEPRINT_ATTACHMENT})")

    # --- columnar queries ---------------------------------------------------------------

    def scans(self, topic: str = SCAN, start_ns: int | None = None,
              end_ns: int | None = None) -> LaserScans:
        """All scans on ``topic`` in the time range, as one block (they must share a layout)."""
        batches = list(self.iter_scans(batch=2**62, topic=topic, start_ns=start_ns,
                                       end_ns=end_ns))
        if len(batches) > 1:
            layouts = {(b.frame_id, b.ranges.shape[1]) for b in batches}
            raise RecordingError(f"{self.path}: {topic} changes layout {len(batches) - 1} times "
                                 f"(frame, beams: {sorted(layouts)}); read it with iter_scans(), "
                                 "which yields one batch per layout")
        if not batches:
            empty = np.zeros(0, np.int64)
            return LaserScans(stamp_ns=empty, log_time_ns=empty.copy(),
                              ranges=np.zeros((0, 0), np.float32),
                              **vars(cdr.ScanParameters("", *[float("nan")] * 6)))
        return batches[0]

    def iter_scans(self, batch: int = 2048, topic: str = SCAN, start_ns: int | None = None,
                   end_ns: int | None = None) -> Iterator[LaserScans]:
        """Scans in batches of ``batch`` (fewer at the end or where the layout changes).

        Only one chunk and one batch are held in memory at a time.
        """
        if batch < 1:
            raise DflogError(f"batch must be at least 1, got {batch}")
        channel_id = self._channel_id(topic, LaserScan.TYPE)
        batcher = _ScanBatcher(batch)
        for _, selected in self._chunk_messages([channel_id], start_ns, end_ns):
            for log_times, messages in selected.values():
                yield from batcher.add(log_times, messages)
        yield from batcher.flush()

    def sonar(self, start_ns: int | None = None, end_ns: int | None = None) -> pl.DataFrame:
        """Every sensor_msgs/Range reading (all Range channels), sorted by ``stamp_ns``."""
        import polars as pl  # loads when a frame is asked for, not with the reader

        ids = self._range_channels()
        return pl.DataFrame(self._sonar_columns(ids, self._fixed_fields(
            dict.fromkeys(ids, Range.TYPE), start_ns, end_ns)[Range.TYPE]), schema={
            "stamp_ns": pl.Int64, "log_time_ns": pl.Int64, "topic": pl.String,
            "frame_id": pl.String, "range_m": pl.Float32, "min_range": pl.Float32,
            "max_range": pl.Float32, "field_of_view": pl.Float32})

    def poses(self, topic: str = POSE, start_ns: int | None = None,
              end_ns: int | None = None) -> pl.DataFrame:
        """Poses on ``topic``: stamp, log time, frame, x, y and yaw ``theta`` (rad)."""
        import polars as pl  # loads when a frame is asked for, not with the reader

        channel_id = self._channel_id(topic, PoseStamped.TYPE)
        return pl.DataFrame(self._pose_columns(self._fixed_fields(
            {channel_id: PoseStamped.TYPE}, start_ns, end_ns)[PoseStamped.TYPE]), schema={
            "stamp_ns": pl.Int64, "log_time_ns": pl.Int64, "frame_id": pl.String,
            "x": pl.Float64, "y": pl.Float64, "theta": pl.Float64})

    def pose_and_sonar_columns(self, topic: str = POSE, sonar: bool = True,
                               ) -> tuple[Columns, Columns | None]:
        """``poses(topic)`` and (with ``sonar``) ``sonar()`` as numpy columns of the same names
        and values, read in one pass, each chunk decompressed once (they share chunks with the
        scans, which are most of their bytes): what a build reads, without loading polars."""
        ids = self._range_channels() if sonar else {}
        fields = self._fixed_fields({self._channel_id(topic, PoseStamped.TYPE):
                                     PoseStamped.TYPE, **dict.fromkeys(ids, Range.TYPE)},
                                    None, None)
        return (self._pose_columns(fields[PoseStamped.TYPE]),
                self._sonar_columns(ids, fields[Range.TYPE]) if sonar else None)

    def _range_channels(self) -> dict[int, str]:
        """Channel id -> topic of every sensor_msgs/Range channel."""
        return {c.id: c.topic for c in self._summary.channels.values()
                if same_type(self._schema_name(c.id), Range.TYPE)}

    @staticmethod
    def _sonar_columns(ids: dict[int, str], fixed: _Fixed) -> Columns:
        """The columns of ``sonar()``, sorted by stamp (ties in file order)."""
        channels, log_times, stamps, fields, frames = fixed
        order = np.argsort(stamps, kind="stable")
        topics = np.array([ids[c] for c in channels.tolist()], dtype=str)
        return {"stamp_ns": stamps[order], "log_time_ns": log_times[order],
                "topic": topics[order], "frame_id": np.array(frames, dtype=str)[order],
                "range_m": fields[order, 3], "min_range": fields[order, 1],
                "max_range": fields[order, 2], "field_of_view": fields[order, 0]}

    @staticmethod
    def _pose_columns(fixed: _Fixed) -> Columns:
        """The columns of ``poses()``."""
        _, log_times, stamps, fields, frames = fixed
        return {"stamp_ns": stamps, "log_time_ns": log_times,
                "frame_id": np.array(frames, dtype=str), "x": fields[:, 0].copy(),
                "y": fields[:, 1].copy(), "theta": quaternions_to_yaws(*fields[:, 3:7].T)}

    def iter_events(self, start_ns: int | None = None, end_ns: int | None = None,
                    ) -> Iterator[tuple[int, int, int, str, str]]:
        """(stamp_ns, log_time_ns, level, name, msg) of each /events log entry."""
        if EVENTS in self._topics:
            for log_time, log in self._decoded(EVENTS, Log.TYPE, start_ns, end_ns):
                yield log.stamp_ns, log_time, log.level, log.name, log.msg

    def events(self, start_ns: int | None = None, end_ns: int | None = None) -> pl.DataFrame:
        """The /events log (empty when the recording has none)."""
        import polars as pl  # loads when a frame is asked for, not with the reader

        return pl.DataFrame(list(self.iter_events(start_ns, end_ns)), orient="row", schema={
            "stamp_ns": pl.Int64, "log_time_ns": pl.Int64, "level": pl.UInt8,
            "name": pl.String, "msg": pl.String})

    def transforms(self) -> list[TransformStamped]:
        """Every transform on /tf_static (empty when the recording has none)."""
        if TF_STATIC not in self._topics:
            return []
        return [transform for _, tf in self._decoded(TF_STATIC, TFMessage.TYPE, None, None)
                for transform in tf.transforms]

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[tuple[str, int, Message]]:
        """(topic, log_time_ns, message) in log-time order (ties in file order).

        Without ``topics``, every channel of a type the codec knows.
        """
        if topics is None:
            ids = [c.id for c in self._summary.channels.values()
                   if cdr.can_decode(self._schema_name(c.id))]
        else:
            ids = [self._channel_id(topic, None) for topic in topics]
        chunks = sorted(self._chunks, key=lambda c: (c.message_start_time, c.chunk_start_offset))
        pending: list[tuple[int, int, int, int, memoryview]] = []
        for ordinal, (chunk, selected) in enumerate(
                self._chunk_messages(ids, start_ns, end_ns, chunks)):
            # nothing in this or any later chunk is logged before this chunk's start time
            while pending and pending[0][0] < chunk.message_start_time:
                yield self._decode_pending(heapq.heappop(pending))
            for channel_id, (log_times, messages) in selected.items():
                for position, (log_time, data) in enumerate(
                        zip(log_times.tolist(), messages, strict=True)):
                    heapq.heappush(pending, (log_time, ordinal, position, channel_id, data))
        while pending:
            yield self._decode_pending(heapq.heappop(pending))

    def frame_ids(self, topic: str) -> set[str]:
        """The header frame ids of the messages on ``topic`` (a type that starts with a
        std_msgs/Header), read from the headers alone."""
        channel_id = self._channel(topic).id
        schema_name = self._schema_name(channel_id)
        return {cdr.header_frame_id(schema_name, data)
                for _, selected in self._chunk_messages([channel_id], None, None)
                for _, messages in selected.values() for data in messages}

    def log_times(self, topic: str) -> np.ndarray:
        """Log times (int64 ns) of every message on ``topic``, in file order, from the indexes."""
        channel_id = self._channel(topic).id
        with self._open() as file:
            parts = [_read_index_entries(file, chunk, channel_id, self.path)[0]
                     for chunk in self._chunks if _may_hold(chunk, channel_id)]
        return np.concatenate(parts) if parts else np.zeros(0, np.int64)

    def corrupt_chunks(self) -> list[RecordingError]:
        """Every chunk that fails its CRC, does not decompress or whose message indexes do not
        match its records, one error each (empty for a sound file). Reads the whole file."""
        found = []
        zstd = zstandard.ZstdDecompressor()
        with self._open() as file:
            for chunk in self._chunks:
                try:
                    with self._in_chunk(chunk):
                        blob = _read_exactly(file, chunk.chunk_start_offset,
                                             chunk.chunk_length + chunk.message_index_length,
                                             self.path)
                        records = memoryview(self._records(blob, chunk, zstd, check=True))
                        if not chunk.message_index_offsets:
                            _walk_messages(records, -1, self.path)  # the records' framing
                        for channel_id in chunk.message_index_offsets:
                            log_times, offsets = _chunk_index_entries(chunk, channel_id, blob,
                                                                      records, self.path)
                            self._payloads(chunk, records, log_times, offsets, channel_id,
                                           check=True)
                except RecordingError as error:
                    found.append(error)
        return found

    # --- internals ----------------------------------------------------------------------

    def _open(self) -> BinaryIO:
        try:
            return open(self.path, "rb")
        except OSError as error:
            raise RecordingError(f"cannot read recording {self.path}: {error.strerror}") from error

    def _schema_name(self, channel_id: int) -> str:
        schema = self._summary.schemas.get(self._summary.channels[channel_id].schema_id)
        return "" if schema is None else schema.name

    def _channel(self, topic: str) -> Channel:
        channel = self._topics.get(topic)
        if channel is None:
            raise RecordingError(f"{self.path}: no channel {topic!r}; it has "
                                 f"{', '.join(sorted(self._topics)) or 'no channels'}")
        return channel

    def _channel_id(self, topic: str, schema_name: str | None) -> int:
        """The channel id of ``topic``, checking it carries ``schema_name`` (or a known type)."""
        channel = self._channel(topic)
        found = self._schema_name(channel.id)
        if schema_name is not None and not same_type(found, schema_name):
            raise RecordingError(f"{self.path}: {topic} carries {found or 'no schema'}, "
                                 f"expected {schema_name}")
        if not cdr.can_decode(found):
            raise RecordingError(f"{self.path}: {topic} carries {found or 'no schema'}, "
                                 "which dflog cannot decode")
        return channel.id

    def _channel_info(self, file: BinaryIO, channel_id: int) -> ChannelInfo:
        chunks = [chunk for chunk in self._chunks if _may_hold(chunk, channel_id)]
        statistics = self._summary.statistics
        if statistics is not None:
            count = statistics.channel_message_counts.get(channel_id, 0)
        else:
            count = sum(len(_read_index_entries(file, c, channel_id, self.path)[0])
                        for c in chunks)
        start = end = None
        if count:
            # Chunks without message indexes may not hold the channel: look on until one does.
            for chunk in chunks:
                times = _read_index_entries(file, chunk, channel_id, self.path)[0]
                if len(times):
                    start = int(times.min())
                    break
            for chunk in reversed(chunks):
                times = _read_index_entries(file, chunk, channel_id, self.path)[0]
                if len(times):
                    end = int(times.max())
                    break
        channel = self._summary.channels[channel_id]
        return ChannelInfo(channel.topic, self._schema_name(channel_id), count, start, end)

    def _chunk_messages(self, channel_ids: list[int], start_ns: int | None, end_ns: int | None,
                        chunks: list[ChunkIndex] | None = None,
                        ) -> Iterator[tuple[ChunkIndex, dict[int, tuple[np.ndarray,
                                                                        list[memoryview]]]]]:
        """Per chunk overlapping the time range: channel -> (log times, CDR payloads).

        Without ``chunks``, the recording's chunks in file order.
        """
        low = -1 if start_ns is None else start_ns
        high = 2**64 if end_ns is None else end_ns
        wanted = [chunk for chunk in (self._chunks if chunks is None else chunks)
                  if chunk.message_end_time >= low and chunk.message_start_time < high
                  and any(_may_hold(chunk, c) for c in channel_ids)]
        for chunk, blob, records in self._loaded(wanted):
            selected = {}
            for channel_id in channel_ids:
                with self._in_chunk(chunk):
                    log_times, offsets = _chunk_index_entries(chunk, channel_id, blob, records,
                                                              self.path)
                if chunk.message_start_time < low or chunk.message_end_time >= high:
                    keep = (log_times >= low) & (log_times < high)
                    log_times, offsets = log_times[keep], offsets[keep]
                if len(log_times):
                    selected[channel_id] = (log_times, self._payloads(chunk, records, log_times,
                                                                      offsets, channel_id))
            yield chunk, selected

    def _loaded(self, chunks: list[ChunkIndex]) -> Iterator[tuple[ChunkIndex, bytes, memoryview]]:
        """(chunk, its record and message indexes, its decompressed records) of each chunk."""
        zstd = zstandard.ZstdDecompressor()
        with self._open() as file:
            for chunk in chunks:
                blob = _read_exactly(file, chunk.chunk_start_offset,
                                     chunk.chunk_length + chunk.message_index_length, self.path)
                yield chunk, blob, memoryview(self._records(blob, chunk, zstd))

    def _records(self, blob: bytes, chunk: ChunkIndex, zstd: zstandard.ZstdDecompressor,
                 check: bool = False) -> bytes:
        """The decompressed records of the chunk starting ``blob`` (``check``: against its
        CRC)."""
        try:
            records = _decompress_chunk(blob, chunk, self.path, zstd)
        except DflogError as error:
            raise self._bad_chunk(chunk, str(error).removeprefix(f"{self.path}: ")) from None
        (crc,) = _UINT32.unpack_from(blob, 9 + 24)
        if check and crc and zlib.crc32(records) != crc:
            raise self._bad_chunk(chunk, "fails its CRC check (its bytes changed after it was "
                                         "written)")
        return records

    @contextmanager
    def _records_read(self, what: str) -> Iterator[None]:
        """mcap's errors reading file-level records as one RecordingError (a corrupt file that
        was opened with ``strict=False``)."""
        try:
            yield
        # a corrupt record length can ask for more memory than there is
        except (McapError, ValueError, EOFError, struct.error, OverflowError,
                MemoryError) as error:
            raise RecordingError(f"{self.path}: unreadable {what} ({error}); run `dflog recover "
                                 f"{self.path} FIXED.mcap` to keep the intact records") from None

    @contextmanager
    def _in_chunk(self, chunk: ChunkIndex) -> Iterator[None]:
        """Name the chunk (offset, time range) in a RecordingError raised about its records."""
        try:
            yield
        except RecordingError as error:
            if isinstance(error, CorruptChunkError):
                raise
            what = str(error).removeprefix(f"{self.path}: ").split("; run `dflog recover")[0]
            raise self._bad_chunk(chunk, what) from None

    def _bad_chunk(self, chunk: ChunkIndex, what: str) -> RecordingError:
        """The error for a corrupt chunk: file, byte offset, log-time range, what is wrong."""
        first = min(c.message_start_time for c in self._chunks)
        start, end = chunk.message_start_time, chunk.message_end_time
        return CorruptChunkError(
            f"{self.path}: corrupt chunk at byte {chunk.chunk_start_offset} (log times "
            f"{start}..{end} ns, {(start - first) / 1e9:.3f}..{(end - first) / 1e9:.3f} s "
            f"into the recording): {what}; run `dflog recover {self.path} FIXED.mcap` to keep "
            "every intact chunk", chunk.chunk_start_offset, start, end)

    def _payloads(self, chunk: ChunkIndex, records: memoryview, log_times: np.ndarray,
                  offsets: np.ndarray, channel_id: int, check: bool = False) -> list[memoryview]:
        """The CDR payload of each message record at ``offsets`` (views, not copies); ``check``:
        each record's opcode, channel and log time against its index entry."""
        raw = np.frombuffer(records, np.uint8)
        if len(offsets) and (offsets.min() < 0 or offsets.max() + MESSAGE_PREFIX > len(raw)
                             or (raw[offsets] != Opcode.MESSAGE).any()):
            raise self._bad_chunk(chunk, f"a message index of channel {channel_id} points at "
                                         "bytes that are not message records")
        if len(offsets) and check:
            channels = raw[offsets[:, None] + np.arange(9, 11)].view("<u2")[:, 0]
            times = raw[offsets[:, None] + np.arange(15, 23)].view("<u8")[:, 0]
            if (channels != channel_id).any() or (times.astype(np.int64) != log_times).any():
                raise self._bad_chunk(chunk, f"a message index of channel {channel_id} does not "
                                             "match the message records it points at")
        unpack = _UINT64.unpack_from
        return [records[at + MESSAGE_PREFIX:at + 9 + unpack(records, at + 1)[0]]
                for at in offsets.tolist()]

    def _fixed_fields(self, schemas: dict[int, str], start_ns: int | None,
                      end_ns: int | None) -> dict[str, _Fixed]:
        """Per schema, PoseStamped and Range: (channel ids, log times, stamps, fields [N,
        count], frame ids) of the messages on its channels of ``schemas`` (channel id ->
        schema; ``cdr.decode_fixed``), chunk by chunk and channel by channel in file order. A
        channel's messages of all chunks are decoded as one array when they share one layout
        (one numpy pass, not one per chunk: a sonar fires a few times a chunk), else chunk by
        chunk, and messages of another layout one by one."""
        # (channel, log times, payloads) of each chunk and channel, in file order; the payloads
        # copied, so that no chunk's decompressed records outlive their chunk
        runs: list[tuple[int, np.ndarray, list[bytes]]] = []
        for _, selected in self._chunk_messages(list(schemas), start_ns, end_ns):
            for channel_id, (log_times, messages) in selected.items():
                runs.append((channel_id, log_times, [bytes(m) for m in messages]))
        by_channel: dict[int, list[int]] = {}
        for i, run in enumerate(runs):
            by_channel.setdefault(run[0], []).append(i)
        parts: dict[str, list[tuple[float, int, np.ndarray, np.ndarray, np.ndarray,
                                    list[str]]]] = {name: [] for name in cdr.FIXED_TAILS}
        for channel_id, mine in by_channel.items():
            name = schemas[channel_id]
            parts[name] += [(key, *part) for key, part in self._channel_fields(
                name, channel_id, [runs[i] for i in mine], mine)]
        return {name: _joined(name, found) for name, found in parts.items()}

    @staticmethod
    def _channel_fields(schema_name: str, channel_id: int,
                        runs: list[tuple[int, np.ndarray, list[bytes]]], order: list[int],
                        ) -> Iterator[tuple[float, tuple[int, np.ndarray, np.ndarray,
                                                         np.ndarray, list[str]]]]:
        """(file-order key, (channel, log times, stamps, fields, frame ids)) of one channel's
        runs, ``order`` holding each run's key."""
        every = [message for run in runs for message in run[2]]
        layout = cdr.FixedLayout.of(schema_name, every[0])
        decoded = cdr.decode_fixed(every, layout)
        if decoded is not None:  # one layout throughout: split back into the runs
            at = 0
            for key, (_, log_times, messages) in zip(order, runs, strict=True):
                n = len(messages)
                yield key, (channel_id, log_times, decoded[0][at:at + n],
                            decoded[1][at:at + n], [layout.frame_id] * n)
                at += n
            return
        for key, (_, log_times, messages) in zip(order, runs, strict=True):
            decoded = cdr.decode_fixed(messages, layout)
            if decoded is None:
                layout = cdr.FixedLayout.of(schema_name, messages[0])
                decoded = cdr.decode_fixed(messages, layout)
            if decoded is not None:
                yield key, (channel_id, log_times, *decoded, [layout.frame_id] * len(messages))
                continue
            for i, message in enumerate(messages):  # the general path: one at a time
                one = cdr.FixedLayout.of(schema_name, message)
                yield key + i / len(messages), (channel_id, log_times[i:i + 1],
                                                *cdr.decode_fixed([message], one),
                                                [one.frame_id])

    def _decoded(self, topic: str, schema_name: str, start_ns: int | None,
                 end_ns: int | None) -> Iterator[tuple[int, Message]]:
        channel_id = self._channel_id(topic, schema_name)
        for _, selected in self._chunk_messages([channel_id], start_ns, end_ns):
            for log_times, messages in selected.values():
                for log_time, data in zip(log_times.tolist(), messages, strict=True):
                    yield log_time, cdr.decode(schema_name, data)

    def _decode_pending(self, item: tuple[int, int, int, int, memoryview],
                        ) -> tuple[str, int, Message]:
        log_time, _, _, channel_id, data = item
        return (self._summary.channels[channel_id].topic, log_time,
                cdr.decode(self._schema_name(channel_id), data))


def _joined(schema_name: str, parts: list[tuple[float, int, np.ndarray, np.ndarray,
                                                np.ndarray, list[str]]]) -> _Fixed:
    """The parts of ``Recording._fixed_fields`` (order key first) as one ``_Fixed``, in file
    order."""
    if not parts:
        dtype, count = cdr.FIXED_TAILS[schema_name][:2]
        empty = np.zeros(0, np.int64)
        return empty, empty, empty, np.zeros((0, count), dtype), []
    parts.sort(key=lambda part: part[0])
    return (np.concatenate([np.full(len(p[2]), p[1], np.int64) for p in parts]),
            np.concatenate([p[2] for p in parts]), np.concatenate([p[3] for p in parts]),
            np.concatenate([p[4] for p in parts]), [f for p in parts for f in p[5]])


class _ScanBatcher:
    """Gathers scans chunk by chunk and cuts them into batches of one layout.

    Payloads of several chunks are decoded together (at least ``_DECODE_GROUP`` scans) so
    numpy's per-call cost is spread over many scans.
    """

    _DECODE_GROUP = 512

    def __init__(self, batch: int) -> None:
        self.batch = batch
        self.layout: cdr.ScanLayout | None = None
        self.undecoded: list[tuple[np.ndarray, list[memoryview]]] = []
        self.undecoded_count = 0
        self.parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.count = 0

    def add(self, log_times: np.ndarray, messages: list[memoryview]) -> Iterator[LaserScans]:
        self.undecoded.append((log_times, messages))
        self.undecoded_count += len(messages)
        if self.undecoded_count >= min(self._DECODE_GROUP, self.batch):
            yield from self._decode()

    def flush(self) -> Iterator[LaserScans]:
        yield from self._decode()
        if self.count:
            yield self._take(self.count)

    def _decode(self) -> Iterator[LaserScans]:
        if not self.undecoded:
            return
        log_times = np.concatenate([times for times, _ in self.undecoded])
        messages = [message for _, group in self.undecoded for message in group]
        self.undecoded, self.undecoded_count = [], 0
        if self.layout is None:
            self.layout = cdr.ScanLayout.of(messages[0])
        decoded = cdr.decode_scans(messages, self.layout)
        if decoded is not None:
            yield from self._append(self.layout, log_times, *decoded)
            return
        for i, message in enumerate(messages):  # the general path: one scan at a time
            layout = cdr.ScanLayout.of(message)
            stamps, ranges = cdr.decode_scans([message], layout)
            yield from self._append(layout, log_times[i:i + 1], stamps, ranges)

    def _append(self, layout: cdr.ScanLayout, log_times: np.ndarray, stamps: np.ndarray,
                ranges: np.ndarray) -> Iterator[LaserScans]:
        if self.layout is not None and layout.signature != self.layout.signature and self.count:
            yield self._take(self.count)
        self.layout = layout
        self.parts.append((stamps, log_times, ranges))
        self.count += len(stamps)
        while self.count >= self.batch:
            yield self._take(self.batch)

    def _take(self, n: int) -> LaserScans:
        if len(self.parts) == 1:
            stamps, log_times, ranges = self.parts[0]
        else:
            stamps, log_times, ranges = (np.concatenate(column)
                                         for column in zip(*self.parts, strict=True))
        self.parts = [(stamps[n:], log_times[n:], ranges[n:])] if n < len(stamps) else []
        self.count -= n
        return LaserScans(stamp_ns=stamps[:n], log_time_ns=log_times[:n], ranges=ranges[:n],
                          **vars(self.layout.parameters()))


def _indexed(file: BinaryIO, indexes: Iterable[MetadataIndex | AttachmentIndex],
             kind: type[_Record]) -> Iterator[_Record]:
    """The records the summary's metadata or attachment ``indexes`` point at, each parsed by
    mcap's stream reader at its offset. (mcap's ``SeekingReader.iter_metadata`` would do the
    same after parsing the whole summary again, which for a long recording, thousands of chunk
    indexes, costs more than the lookup; the summary is already read.)"""
    for index in indexes:
        file.seek(index.offset)
        record = next(StreamReader(file, skip_magic=True).records)
        if not isinstance(record, kind):
            raise McapError(f"the index points at byte {index.offset}, which holds a "
                            f"{type(record).__name__} record, expected a {kind.__name__}")
        yield record


def _read_summary(path: Path) -> tuple[Summary, int]:
    """The summary and the byte at which the summary section starts."""
    check_recording(path)
    size = path.stat().st_size
    with open(path, "rb") as file:
        check_magic(path, file.read(len(MAGIC)))
        footer_at = size - len(MAGIC) - _FOOTER.size
        file.seek(max(footer_at, 0))
        tail = file.read()
        recover = f"run `dflog recover {path} FIXED.mcap` to rebuild it"
        if footer_at < len(MAGIC) or tail[-len(MAGIC):] != MAGIC or tail[0] != Opcode.FOOTER:
            raise RecordingError(f"{path}: truncated recording: no MCAP footer at the end (the "
                                 f"writer did not finish, e.g. it crashed); {recover}")
        _, _, summary_start, _, summary_crc = _FOOTER.unpack_from(tail)
        if summary_start == 0:
            raise RecordingError(f"{path}: the recording has no summary (index); {recover}")
        if summary_crc:
            summary = _read_exactly(file, summary_start, footer_at - summary_start, path)
            if zlib.crc32(tail[:_FOOTER.size - 4], zlib.crc32(summary)) != summary_crc:
                raise RecordingError(f"{path}: the summary (index) fails its CRC check; "
                                     f"{recover}")
        file.seek(0)
        try:
            result = SeekingReader(file).get_summary()
        except (McapError, ValueError, struct.error) as error:
            raise RecordingError(f"{path}: unreadable summary ({error}); {recover}") from error
    if result is None or (not result.chunk_indexes and result.statistics is not None
                          and result.statistics.message_count):
        raise RecordingError(f"{path}: the recording has no chunk index; {recover}")
    return result, summary_start


def read_checked_summary(path: Path) -> tuple[Summary, bool | None]:
    """The summary of a finished recording, checked against its CRC (RecordingError when it
    has none or it fails), and whether its data section matches its CRC (None: it has none)."""
    summary, summary_start = _read_summary(path)
    return summary, _data_section_sound(path, summary_start)


def check_recording(path: Path) -> None:
    """Refuse anything but a regular file, by name (a FIFO would block the reader forever)."""
    if path.is_dir():
        raise RecordingError(f"{path}: a folder, expected a recording (.mcap file)")
    if not path.exists():
        raise RecordingError(f"{path}: no such recording")
    check_regular(path, "recording (.mcap file)", RecordingError)


def _data_section_sound(path: Path, summary_start: int) -> bool | None:
    """Whether the data section matches the CRC of the DataEnd record just before the summary;
    None when it has none (zero: the writer did not compute it)."""
    data_end = summary_start - _DATA_END.size
    if data_end < len(MAGIC):
        return None
    with open(path, "rb") as file:
        opcode, length, stored = _DATA_END.unpack(
            _read_exactly(file, data_end, _DATA_END.size, path))
        if opcode != Opcode.DATA_END or length != 4 or not stored:
            return None
        file.seek(0)
        crc, left = 0, data_end
        while left > 0 and (piece := file.read(min(left, 1 << 20))):
            crc, left = zlib.crc32(piece, crc), left - len(piece)
    return crc == stored


def _read_exactly(file: BinaryIO, offset: int, length: int, path: Path) -> bytes:
    file.seek(offset)
    data = file.read(length)
    if len(data) != length:
        raise RecordingError(f"{path}: the index points at bytes {offset}..{offset + length}, past "
                         "the end of the file")
    return data


def _may_hold(chunk: ChunkIndex, channel_id: int) -> bool:
    """Whether a chunk can hold messages of a channel (always, if it lacks message indexes)."""
    return not chunk.message_index_offsets or channel_id in chunk.message_index_offsets


def _decompress_chunk(blob: bytes, chunk: ChunkIndex, path: Path,
                      zstd: zstandard.ZstdDecompressor | None = None) -> bytes:
    """The records of the chunk record that starts ``blob``, once its header agrees with its
    index entry (the summary, which has a CRC of its own)."""
    at = 9 + _CHUNK_HEADER.size
    if len(blob) < at or blob[0] != Opcode.CHUNK:
        raise RecordingError(f"{path}: the chunk index points at byte {chunk.chunk_start_offset}, "
                             f"which holds no chunk record")
    start, end, uncompressed_size, _, name_length = _CHUNK_HEADER.unpack_from(blob, 9)
    compression = bytes(blob[at:at + name_length]).decode("ascii", "replace")
    at += name_length
    data_length = _UINT64.unpack_from(blob, at)[0] if at + 8 <= len(blob) else -1
    if ((start, end, uncompressed_size, compression, data_length)
            != (chunk.message_start_time, chunk.message_end_time, chunk.uncompressed_size,
                chunk.compression, chunk.compressed_size)
            or at + 8 + data_length > len(blob)):
        raise RecordingError(f"{path}: the chunk record at byte {chunk.chunk_start_offset} does "
                             "not match its index entry (times, sizes or compression)")
    data = memoryview(blob)[at + 8:at + 8 + data_length]
    try:
        if compression == "zstd":
            zstd = zstd or zstandard.ZstdDecompressor()
            return zstd.decompress(data, max_output_size=uncompressed_size)
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.decompress(data)
        if compression == "":
            return bytes(data)
    except (zstandard.ZstdError, RuntimeError) as error:
        raise RecordingError(f"{path}: the chunk at byte {chunk.chunk_start_offset} does not "
                             f"decompress ({error})") from error
    raise RecordingError(f"{path}: the chunk at byte {chunk.chunk_start_offset} uses compression "
                         f"{compression!r}; expected zstd, lz4 or none")


def _chunk_index_entries(chunk: ChunkIndex, channel_id: int, blob: bytes, records: memoryview,
                         path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(log times, offsets in ``records``) of a channel's messages in a loaded chunk.

    ``blob`` holds the chunk record and its message indexes; a chunk without message indexes
    is walked record by record.
    """
    if not chunk.message_index_offsets:
        return _walk_messages(records, channel_id, path)
    offset = chunk.message_index_offsets.get(channel_id)
    if offset is None:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return _parse_message_index(blob, offset - chunk.chunk_start_offset, path)


def _read_index_entries(file: BinaryIO, chunk: ChunkIndex, channel_id: int,
                        path: Path) -> tuple[np.ndarray, np.ndarray]:
    """As ``_chunk_index_entries``, reading only the channel's message index when there is one."""
    offset = chunk.message_index_offsets.get(channel_id)
    if offset is None:
        blob = _read_exactly(file, chunk.chunk_start_offset, chunk.chunk_length, path)
        records = memoryview(_decompress_chunk(blob, chunk, path))
        return _chunk_index_entries(chunk, channel_id, blob, records, path)
    (byte_count,) = _UINT32.unpack(_read_exactly(file, offset + 11, 4, path))
    return _parse_message_index(_read_exactly(file, offset, 15 + byte_count, path), 0, path)


def _parse_message_index(data: bytes, at: int, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(log times, offsets) of the MessageIndex record at byte ``at`` of ``data``."""
    byte_count = -1
    if at >= 0 and at + 15 <= len(data) and data[at] == Opcode.MESSAGE_INDEX:
        (byte_count,) = _UINT32.unpack_from(data, at + 11)
    if byte_count < 0 or byte_count % 16 or at + 15 + byte_count > len(data):
        raise RecordingError(f"{path}: a chunk's message index is not a valid MessageIndex record; "
                             f"run `dflog recover {path} FIXED.mcap` to rebuild the indexes")
    entries = np.frombuffer(data, "<u8", count=byte_count // 8, offset=at + 15)
    entries = entries.reshape(-1, 2).astype(np.int64)
    return entries[:, 0], entries[:, 1]


def _walk_messages(records: memoryview, channel_id: int,
                   path: Path) -> tuple[np.ndarray, np.ndarray]:
    log_times, offsets = [], []
    at, end = 0, len(records)
    while at < end:
        opcode, length = RECORD_HEADER.unpack_from(records, at) if at + 9 <= end else (0, -1)
        short_message = opcode == Opcode.MESSAGE and length < MESSAGE_PREFIX - 9
        if length < 0 or at + 9 + length > end or short_message:
            raise RecordingError(f"{path}: a chunk's record at byte {at} runs past the chunk's "
                                 f"end; run `dflog recover {path} FIXED.mcap` to keep its "
                                 "readable part")
        if opcode == Opcode.MESSAGE and struct.unpack_from("<H", records, at + 9)[0] == channel_id:
            log_times.append(_UINT64.unpack_from(records, at + 15)[0])
            offsets.append(at)
        at += 9 + length
    return np.array(log_times, np.int64), np.array(offsets, np.int64)

