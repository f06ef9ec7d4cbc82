"""Cut a recording to a window of log time and a set of topics, chunk by chunk.

What is kept is the same messages, byte for byte: each message record (channel, sequence, log
time, publish time, data) is copied as it was written. Per source chunk, in file order:

- a chunk that holds only kept messages (every one on a kept topic and inside the window) is
  copied as it is, compressed bytes and message indexes included: nothing is decompressed
  into new bytes or compressed again;
- a chunk that holds some is rebuilt from its kept message records (zstd) with fresh message
  indexes; a chunk that holds none is left out.

The output keeps the source's schema and channel ids (so copied chunks stay valid), with the
schemas and channels of the kept messages only, every metadata record and attachment (the rig,
the session, the import counts, the blueprint), a ``dflog.cut`` metadata record saying what
was cut, and a fresh summary (statistics, chunk, metadata and attachment indexes, CRCs) that
``dflog info`` and ``mcap``'s readers read.

Latched data: a channel offered transient_local (``/tf_static``, the rig's mounts, and any
latched topic of an imported bag) holds state, not events. Its kept messages logged before the
window are carried into the cut at the window's start: log time = the window's start; channel,
sequence, publish time and data as they were. A cut that starts after the first ``/tf_static``
still places every sensor.

The source is checked whole before anything is written (``open_recording``, strict), and the
output is written beside its name and renamed only when complete (``output_file``).
"""

from __future__ import annotations

import io
import os
import re
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.summary import Summary
from mcap.writer import LIBRARY_IDENTIFIER

from dflog import __version__
from dflog.errors import DflogError, RecordingError
from dflog.recording.chunks import ChunkWriter
from dflog.recording.contract import CUT_METADATA, TF_STATIC
from dflog.recording.mcap_layout import RECORD_HEADER
from dflog.recording.reader import Recording, open_recording
from dflog.recording.selection import (
    EVERY_TOPIC,
    WHOLE_LOG,
    TimeWindow,
    TopicFilter,
    WindowRequest,
)
from dflog.world.output_files import output_file

# rosbag2's offered QoS YAML of a latched (transient_local) publisher
_TRANSIENT_LOCAL = re.compile(r"durability:\s*1\b")


@dataclass
class CutReport:
    """What ``cut_recording`` kept, dropped and how it wrote the chunks."""

    source: Path
    first_ns: int  # the source's first log time: "seconds from the start" count from it
    window: TimeWindow
    kept: Counter[str] = field(default_factory=Counter)  # messages per topic
    carried: Counter[str] = field(default_factory=Counter)  # latched, moved to the start
    source_messages: int = 0
    copied_chunks: int = 0  # copied as they were
    rebuilt_chunks: int = 0  # rebuilt from their kept records

    def window_text(self) -> str:
        """The window in seconds from the source's start, e.g. ``12.500..60.000 s``."""
        def seconds(ns: int | None, default: str) -> str:
            return default if ns is None else f"{(ns - self.first_ns) / 1e9:.3f}"

        return (f"{seconds(self.window.start_ns, 'start')}..{seconds(self.window.end_ns, 'end')}"
                " s from the recording's start (start included, end excluded)")

    def lines(self) -> list[str]:
        """A human summary, one fact a line."""
        lines = [f"kept {sum(self.kept.values())} of {self.source_messages} messages on "
                 f"{len(self.kept)} channels, log times {self.window_text()}",
                 f"chunks: {self.copied_chunks} copied as they were, {self.rebuilt_chunks} "
                 "rebuilt from their kept messages"]
        lines += [f"carried {count} latched {topic} message(s) from before the window to its "
                  "start" for topic, count in sorted(self.carried.items())]
        lines += [f"  {topic}: {count}" for topic, count in sorted(self.kept.items())]
        return lines


def cut_recording(source: str | os.PathLike[str], out: str | os.PathLike[str],
                  topics: TopicFilter = EVERY_TOPIC, window: WindowRequest = WHOLE_LOG,
                  force: bool = False,
                  progress: Callable[[int, int], None] | None = None) -> CutReport:
    """Write the messages of ``source`` on ``topics`` inside ``window`` to a new recording at
    ``out`` (an existing one is replaced only with ``force``); ``progress(done, total)`` after
    each chunk. Refuses, before writing, a pattern that matches nothing, a window outside the
    recording and a cut that would keep no message."""
    source, out = Path(source), Path(out)
    recording = open_recording(source)  # a regular file, whole and sound
    if out.exists() and out.resolve() == source.resolve():
        raise DflogError(f"{out}: the output must be a new file, not the recording it cuts")
    with open(source, "rb") as file:
        reader = SeekingReader(file)
        summary = reader.get_summary()
        header = reader.get_header()
        metadata = list(reader.iter_metadata())
        attachments = list(reader.iter_attachments())
    if summary is None:  # open_recording refuses a file without one; this is for the types
        raise RecordingError(f"{source}: the recording has no summary")
    topics.check_matched(recording.channels, str(source))
    starts = [c.start_ns for c in recording.channels.values() if c.start_ns is not None]
    ends = [c.end_ns for c in recording.channels.values() if c.end_ns is not None]
    if not starts or not ends:
        raise RecordingError(f"{source}: the recording has no messages to cut")
    first_ns = min(starts)
    resolved = window.resolve(first_ns, max(ends), str(source))
    plan = _plan(recording, summary, topics, resolved)
    report = CutReport(source, first_ns, resolved,
                       source_messages=sum(c.message_count for c in recording.channels.values()))
    if not plan.kept_count:  # latched state alone is no cut
        raise DflogError(f"{source}: the cut keeps no message: no message of "
                         f"{', '.join(sorted(plan.topics)) or 'any topic'} is logged in "
                         f"{report.window_text()}")
    with output_file(out, force) as partial, open(source, "rb") as file, \
            open(partial, "wb") as target:
        writer = ChunkWriter(target, header.profile,
                             f"dflog/{__version__} {LIBRARY_IDENTIFIER}")
        for schema_id in sorted({summary.channels[c].schema_id for c in plan.channel_ids}):
            if schema_id in summary.schemas:
                writer.schema(summary.schemas[schema_id])
        for channel_id in sorted(plan.channel_ids):
            writer.channel(summary.channels[channel_id])
        for record in metadata:
            writer.metadata(record)
        writer.metadata(Metadata(name=CUT_METADATA,
                                 metadata=_cut_metadata(source, topics, resolved)))
        for record in attachments:
            writer.attachment(record)
        carried = list(_carried(file, summary, plan, resolved))
        _rebuilt_chunk(writer, carried)
        for topic in (summary.channels[m.channel_id].topic for m in carried):
            report.carried[topic] += 1
        for done, index in enumerate(plan.chunks, start=1):
            _cut_chunk(file, index, plan, resolved, writer, report)
            if progress is not None:
                progress(done, len(plan.chunks))
        writer.finish()
    for message in carried:  # counted once written, as kept messages are
        report.kept[summary.channels[message.channel_id].topic] += 1
    return report


@dataclass
class _Plan:
    """What to read: the kept channels and the chunks that may hold kept messages."""

    topics: set[str]  # the topics the filter keeps
    channel_ids: set[int]  # channels with a kept or carried message
    kept_count: int  # messages inside the window on kept channels
    carried_ids: set[int]  # latched channels with a kept message before the window
    chunks: list[ChunkIndex]


def _plan(recording: Recording, summary: Summary, topics: TopicFilter,
          window: TimeWindow) -> _Plan:
    """Which channels and chunks the cut needs, from the message indexes alone."""
    start = -1 if window.start_ns is None else window.start_ns
    end = 2**64 if window.end_ns is None else window.end_ns
    kept_topics = {c.topic for c in summary.channels.values() if topics.keeps(c.topic)}
    channel_ids: set[int] = set()
    carried_ids: set[int] = set()
    kept_count = 0
    for channel_id, channel in summary.channels.items():
        if channel.topic not in kept_topics:
            continue
        times = recording.log_times(channel.topic)
        inside = int(np.count_nonzero((times >= start) & (times < end)))
        kept_count += inside
        if inside:
            channel_ids.add(channel_id)
        if _latched(channel) and np.any(times < start):
            channel_ids.add(channel_id)
            carried_ids.add(channel_id)
    chunks = sorted((c for c in summary.chunk_indexes
                     if c.message_end_time >= start and c.message_start_time < end
                     and (not c.message_index_offsets
                          or channel_ids.intersection(c.message_index_offsets))),
                    key=lambda c: c.chunk_start_offset)
    return _Plan(kept_topics, channel_ids, kept_count, carried_ids, chunks)


def _latched(channel: Channel) -> bool:
    """Whether a channel holds state a late reader needs (offered transient_local)."""
    qos = channel.metadata.get("offered_qos_profiles", "")
    return channel.topic == TF_STATIC or bool(_TRANSIENT_LOCAL.search(qos))


def _carried(file: BinaryIO, summary: Summary, plan: _Plan,
             window: TimeWindow) -> Iterator[Message]:
    """The latched channels' messages before the window, re-logged at its start."""
    start = window.start_ns
    if start is None or not plan.carried_ids:
        return
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if index.message_start_time >= start or (
                index.message_index_offsets
                and not plan.carried_ids.intersection(index.message_index_offsets)):
            continue
        for record in _chunk_records(file, index)[1]:
            if (isinstance(record, Message) and record.channel_id in plan.carried_ids
                    and record.log_time < start):
                yield Message(channel_id=record.channel_id, log_time=start, data=record.data,
                              publish_time=record.publish_time, sequence=record.sequence)


def _chunk_records(file: BinaryIO, index: ChunkIndex) -> tuple[bytes, list[McapRecord]]:
    """The chunk record and its message indexes as stored, and the chunk's records."""
    file.seek(index.chunk_start_offset)
    blob = file.read(index.chunk_length + index.message_index_length)
    if len(blob) != index.chunk_length + index.message_index_length or blob[0] != Opcode.CHUNK:
        raise RecordingError(f"{file.name}: no whole chunk at byte {index.chunk_start_offset}, "
                             "where the index points")
    chunk = Chunk.read(ReadDataStream(io.BytesIO(blob[RECORD_HEADER.size:index.chunk_length])))
    return blob, breakup_chunk(chunk)


def _cut_chunk(file: BinaryIO, index: ChunkIndex, plan: _Plan, window: TimeWindow,
               writer: ChunkWriter, report: CutReport) -> None:
    """Copy one source chunk as it is, rebuild it from its kept messages, or leave it out."""
    blob, records = _chunk_records(file, index)
    schema_ids = {writer.channels[c].schema_id for c in plan.channel_ids}
    kept: list[Message] = []
    whole = bool(index.message_index_offsets)  # a chunk without indexes gets new ones
    for record in records:
        if isinstance(record, Message):
            keep = record.channel_id in plan.channel_ids and window.contains(record.log_time)
            if keep:
                kept.append(record)
            whole = whole and keep
        elif isinstance(record, Channel):
            whole = whole and record.id in plan.channel_ids
        elif isinstance(record, Schema):
            whole = whole and record.id in schema_ids
    if whole and kept:
        writer.copy_chunk(blob, index)
        report.copied_chunks += 1
    elif kept:
        _rebuilt_chunk(writer, kept)
        report.rebuilt_chunks += 1
    for message in kept:
        report.kept[writer.channels[message.channel_id].topic] += 1


def _rebuilt_chunk(writer: ChunkWriter, messages: list[Message]) -> None:
    """A new zstd chunk of ``messages`` (in the order given) with fresh message indexes."""
    for message in messages:
        writer.message(message)
    writer.close_chunk()


def _cut_metadata(source: Path, topics: TopicFilter, window: TimeWindow) -> dict[str, str]:
    """The ``dflog.cut`` record: where the cut came from and what it selected."""
    return {"source_file": source.name,
            "start_ns": "" if window.start_ns is None else str(window.start_ns),
            "end_ns": "" if window.end_ns is None else str(window.end_ns),
            "topics": " ".join(topics.topics), "exclude": " ".join(topics.exclude)}
