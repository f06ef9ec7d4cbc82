"""dflog's own MCAP file writer: records laid out in the data section, zstd chunks with their
message indexes, the summary and the footer, each record serialised by ``mcap``'s public record
classes (``mcap.records``: the spec's layouts).

Why not ``mcap.writer.Writer``: how a recording's chunks are compressed is part of what dflog
promises (the same input gives the same bytes; a live chunk is a zstd frame with a block per
record, so a chunk cut by a crash still decompresses up to its last whole message), and that
writer compresses a chunk its own way, with no say for the caller. Laying the records out here
keeps the bytes in dflog's hands whatever ``mcap`` version is installed; the layout is the one
``mcap``'s writer 1.6 produces (schemas and channels inside the chunk that first needs them,
message indexes right after their chunk, every summary group with its offset), so files written
before are byte for byte what this writes now. ``RecordingWriter`` and ``dflog cut`` both write
through it.
"""

from __future__ import annotations

import zlib
from collections import Counter
from collections.abc import Callable
from typing import BinaryIO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from dflog.recording.mcap_layout import MAGIC, RECORD_HEADER

Compress = Callable[[bytes], bytes]  # a chunk's records -> one zstd frame


class ChunkWriter:
    """An MCAP file written record by record into ``target`` (a file opened for writing at its
    start), keeping the schema and channel ids it is given, so that chunks of another file with
    the same ids can be copied into it as they are (``copy_chunk``).

    Messages go into the open chunk; ``close_chunk`` compresses it with ``compress`` (default:
    one zstd frame, level 3, with its content size) and writes it with its message indexes.
    Metadata and attachments are written at once, between chunks. ``finish`` closes the open
    chunk and writes the data end (with the CRC of the whole data section), the summary
    (schemas, channels, statistics, chunk, attachment and metadata indexes, each group's offset)
    and the footer (with the summary's CRC). Nothing is flushed to the OS: the caller does.
    """

    def __init__(self, target: BinaryIO, profile: str, library: str,
                 compress: Compress | None = None) -> None:
        self._target = target
        self._offset = 0
        self._crc = 0
        self._compress = compress or zstandard.ZstdCompressor().compress
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._counts: Counter[int] = Counter()
        self._times: list[int] = []  # the first and last log time of each chunk
        self._chunk = RecordBuilder()  # the open chunk's records
        self._chunk_entries: dict[int, list[tuple[int, int]]] = {}  # channel -> (time, offset)
        self._write(MAGIC)
        self.record(Header(profile=profile, library=library))

    def schema(self, schema: Schema, in_chunk: bool = False) -> None:
        """Define ``schema``: in the data section now, or ``in_chunk`` at the head of the next
        chunk written (where a reader of that chunk alone finds it)."""
        self.schemas[schema.id] = schema
        if in_chunk:
            schema.write(self._chunk)
        else:
            self.record(schema)

    def channel(self, channel: Channel, in_chunk: bool = False) -> None:
        """Define ``channel``, as ``schema`` does a schema."""
        self.channels[channel.id] = channel
        if in_chunk:
            channel.write(self._chunk)
        else:
            self.record(channel)

    def metadata(self, record: Metadata) -> None:
        offset, length = self.record(record)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=record.name))

    def attachment(self, record: Attachment) -> None:
        offset, length = self.record(record)
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=length, log_time=record.log_time,
            create_time=record.create_time, data_size=len(record.data), name=record.name,
            media_type=record.media_type))

    def message(self, message: Message) -> None:
        """Add ``message`` to the open chunk."""
        self._chunk_entries.setdefault(message.channel_id, []).append(
            (message.log_time, self._chunk.count))
        message.write(self._chunk)

    def close_chunk(self) -> None:
        """Write the open chunk and its message indexes; a chunk without messages is not
        written (definitions added to it wait for the next one)."""
        if not self._chunk_entries:
            return
        entries, self._chunk_entries = self._chunk_entries, {}
        records = self._chunk.end()
        times = [time for channel in entries.values() for time, _ in channel]
        start, end = min(times), max(times)
        data = self._compress(records)
        chunk_start, chunk_length = self.record(Chunk(
            compression="zstd", data=data, message_start_time=start, message_end_time=end,
            uncompressed_crc=zlib.crc32(records), uncompressed_size=len(records)))
        offsets = {}
        index_start = self._offset
        for channel_id, channel_entries in entries.items():
            offsets[channel_id] = self.record(MessageIndex(
                channel_id=channel_id, records=channel_entries))[0]
        self._add_index(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start,
            chunk_length=chunk_length, message_index_offsets=offsets,
            message_index_length=self._offset - index_start, compression="zstd",
            compressed_size=len(data), uncompressed_size=len(records)),
            Counter({c: len(e) for c, e in entries.items()}))

    def copy_chunk(self, blob: bytes, index: ChunkIndex) -> None:
        """A chunk of another file and its message indexes, as stored (``blob``); ``index`` is
        its index entry there. The open chunk is closed first, to keep the order."""
        self.close_chunk()
        moved = self._offset - index.chunk_start_offset
        self._write(blob)
        self._add_index(ChunkIndex(
            message_start_time=index.message_start_time,
            message_end_time=index.message_end_time, chunk_start_offset=self._offset - len(blob),
            chunk_length=index.chunk_length,
            message_index_offsets={c: at + moved for c, at in index.message_index_offsets.items()},
            message_index_length=index.message_index_length, compression=index.compression,
            compressed_size=index.compressed_size, uncompressed_size=index.uncompressed_size),
            _index_counts(blob[index.chunk_length:]))

    def finish(self) -> None:
        """Close the open chunk; write the data end, the summary, the footer and the magic."""
        self.close_chunk()
        self.record(DataEnd(data_section_crc=self._crc))
        summary_start = self._offset
        builder = RecordBuilder()
        offsets = []
        counts = self._counts
        statistics = Statistics(
            message_count=sum(counts.values()), schema_count=len(self.schemas),
            channel_count=len(self.channels), attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=min(self._times, default=0),
            message_end_time=max(self._times, default=0),
            channel_message_counts={c: counts[c] for c in sorted(counts)})
        groups: list[tuple[Opcode, list[McapRecord]]] = [
            (Opcode.SCHEMA, [self.schemas[i] for i in sorted(self.schemas)]),
            (Opcode.CHANNEL, [self.channels[i] for i in sorted(self.channels)]),
            (Opcode.STATISTICS, [statistics]),
            (Opcode.CHUNK_INDEX, list(self._chunk_indexes)),
            (Opcode.ATTACHMENT_INDEX, list(self._attachment_indexes)),
            (Opcode.METADATA_INDEX, list(self._metadata_indexes))]
        for opcode, group in groups:
            group_start = builder.count
            for record in group:
                record.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + group_start,
                                         group_length=builder.count - group_start))
        offsets_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        footer_fields = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=offsets_start,
               summary_crc=0).write(footer_fields)
        crc = zlib.crc32(footer_fields.end()[:-4], zlib.crc32(summary))  # all but the CRC
        self._target.write(summary)
        self._offset += len(summary)
        self.record(Footer(summary_start=summary_start, summary_offset_start=offsets_start,
                           summary_crc=crc))
        self._target.write(MAGIC)

    def record(self, record: McapRecord) -> tuple[int, int]:
        """Write one record in the data section; (its offset, its length)."""
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        self._write(data)
        return self._offset - len(data), len(data)

    def _add_index(self, index: ChunkIndex, counts: Counter[int]) -> None:
        self._chunk_indexes.append(index)
        self._counts.update(counts)
        self._times += [index.message_start_time, index.message_end_time]

    def _write(self, data: bytes) -> None:
        self._target.write(data)
        self._offset += len(data)
        self._crc = zlib.crc32(data, self._crc)


def _index_counts(indexes: bytes) -> Counter[int]:
    """Messages per channel, from a chunk's MessageIndex records as stored (channel id, then the
    entries' byte count, 16 bytes an entry)."""
    counts: Counter[int] = Counter()
    at = 0
    while at < len(indexes):
        _, length = RECORD_HEADER.unpack_from(indexes, at)
        channel_id = int.from_bytes(indexes[at + 9:at + 11], "little")
        counts[channel_id] += int.from_bytes(indexes[at + 11:at + 15], "little") // 16
        at += RECORD_HEADER.size + length
    return counts
