"""Rebuild a normal indexed recording from one cut short (crash, power cut) or with a bad tail.

Records are read in file order with ``mcap``'s StreamReader and copied through ``mcap``'s
Writer, which writes fresh indexes and a summary. What is kept:

- every complete chunk whose decompressed records match its CRC (one output chunk each);
  a chunk that fails its CRC or does not decompress is dropped and reading goes on after it;
- metadata records, and attachments whose CRC matches;
- from a chunk cut by the end of the file, the complete records at its start when they can
  be decompressed: all of them for an uncompressed chunk, the records in whole zstd blocks
  (128 KiB each) for a zstd one, so a small chunk (a second of sonar and scans) is lost whole.
  These records carry no CRC of their own.

Reading stops at the first record that cannot be read (the cut, or garbage).
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import zstandard
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from dflog.errors import DflogError, RecordingError
from dflog.recording.mcap_layout import MAGIC, RECORD_HEADER, check_magic
from dflog.recording.writer import CHUNK_BYTES, output_file

_CHUNK_FIXED = struct.Struct("<BQQQQII")  # opcode, length, start, end, size, crc, name length
_ZSTD_PIECE = 16 * 1024  # partial chunks are fed to zstd in pieces, so garbage loses one piece


@dataclass
class RecoveryReport:
    """What ``recover`` copied and what it had to leave behind."""

    source_bytes: int
    read_bytes: int = 0  # bytes of the source read as whole records
    finished: bool = False  # the source already had its end-of-data record
    stop_reason: str = ""
    messages: int = 0
    chunks: int = 0
    partial_chunk_messages: int = 0  # messages kept from a chunk cut by the end of the file
    lost_chunks: list[str] = field(default_factory=list)
    metadata: list[str] = field(default_factory=list)
    attachments: list[str] = field(default_factory=list)
    lost_attachments: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        """A human summary, one fact a line."""
        lost = self.source_bytes - self.read_bytes
        lines = [f"kept {self.messages} messages: {self.chunks} whole chunks"
                 + (f" and {self.partial_chunk_messages} messages of a cut chunk"
                    if self.partial_chunk_messages else ""),
                 f"kept metadata: {', '.join(self.metadata) or 'none'}",
                 f"kept attachments: {', '.join(self.attachments) or 'none'}"]
        if self.finished:
            lines.append("the source was complete up to its summary; nothing was lost")
        else:
            lines.append(f"stopped at byte {self.read_bytes} of {self.source_bytes} "
                         f"({lost} bytes not read): {self.stop_reason}")
        lines += [f"lost chunk: {reason}" for reason in self.lost_chunks]
        lines += [f"lost attachment: {name}" for name in self.lost_attachments]
        return lines


class _Copier:
    """Copies records into a new file, mapping schema and channel ids to the new writer's."""

    def __init__(self, out: Path, header: Header, report: RecoveryReport) -> None:
        self.report = report
        try:
            self.writer = McapWriter(str(out), chunk_size=CHUNK_BYTES,
                                     compression=CompressionType.ZSTD)
        except OSError as error:
            raise DflogError(f"cannot create {out}: {error.strerror}") from error
        self.writer.start(profile=header.profile, library=header.library)
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, int] = {}

    def copy(self, record: McapRecord) -> None:
        if isinstance(record, Schema) and record.id not in self.schemas:
            self.schemas[record.id] = self.writer.register_schema(
                record.name, record.encoding, record.data)
        elif isinstance(record, Channel) and record.id not in self.channels:
            schema_id = self.schemas.get(record.schema_id, 0) if record.schema_id else 0
            self.channels[record.id] = self.writer.register_channel(
                record.topic, record.message_encoding, schema_id, record.metadata)
        elif isinstance(record, Message) and record.channel_id in self.channels:
            self.writer.add_message(self.channels[record.channel_id], record.log_time,
                                    record.data, record.publish_time, record.sequence)
            self.report.messages += 1
        elif isinstance(record, Metadata):
            self.writer.add_metadata(record.name, record.metadata)
            self.report.metadata.append(record.name)

    def copy_chunk(self, records: list[McapRecord]) -> None:
        for record in records:
            self.copy(record)
        self.writer.flush()  # keep the source's chunk boundaries

    def finish(self) -> None:
        self.writer.finish()


def recover(broken: str | os.PathLike[str], out: str | os.PathLike[str]) -> RecoveryReport:
    """Copy every readable record of ``broken`` into a new indexed recording at ``out``."""
    broken, out = Path(broken), Path(out)
    if broken.is_dir():
        raise RecordingError(f"{broken}: a folder, expected a recording (.mcap file)")
    if not broken.is_file():
        raise RecordingError(f"{broken}: no such recording")
    if out.exists() and out.resolve() == broken.resolve():
        raise DflogError(f"{out}: the output must be a new file, not the recording to recover")
    report = RecoveryReport(source_bytes=broken.stat().st_size)
    with open(broken, "rb") as source:
        check_magic(broken, source.read(len(MAGIC)))
        source.seek(0)
        with output_file(out, force=True) as partial:
            copier = _copy_records(source, partial, report)
            if copier is None:
                raise RecordingError(f"{broken}: nothing to recover: no readable MCAP header "
                                     f"({report.stop_reason})")
            if not report.finished:
                _copy_cut_chunk(source, report.read_bytes, copier)
            copier.finish()
    return report


def _copy_records(source: BinaryIO, out: Path, report: RecoveryReport) -> _Copier | None:
    """Copy whole records until the end of the data section or the first unreadable record."""
    records = StreamReader(source, emit_chunks=True,
                           record_size_limit=report.source_bytes).records
    copier: _Copier | None = None
    report.read_bytes = len(MAGIC)
    while True:
        start = report.read_bytes
        try:
            record = next(records)
        except (McapError, ValueError, struct.error) as error:
            report.stop_reason = _describe_stop(source, start, error)
            return copier
        report.read_bytes = source.tell()
        if isinstance(record, Header):
            copier = _Copier(out, record, report)
        elif copier is None:
            report.stop_reason = f"the first record is a {type(record).__name__}, not a header"
            return None
        elif isinstance(record, DataEnd):
            report.finished = True
            return copier
        elif isinstance(record, Chunk):
            _copy_chunk(record, start, copier)
        elif isinstance(record, Attachment):
            _copy_attachment(source, record, start, copier)
        else:
            copier.copy(record)


def _copy_chunk(chunk: Chunk, start: int, copier: _Copier) -> None:
    try:
        records = breakup_chunk(chunk, validate_crc=True)
    except (McapError, ValueError, struct.error, zstandard.ZstdError) as error:
        copier.report.lost_chunks.append(f"the chunk at byte {start}: {error}")
        return
    copier.copy_chunk(records)
    copier.report.chunks += 1


def _copy_attachment(source: BinaryIO, attachment: Attachment, start: int, copier: _Copier) -> None:
    end = source.tell()
    source.seek(start)
    raw = source.read(end - start)
    (stored_crc,) = struct.unpack_from("<I", raw, len(raw) - 4)
    if stored_crc and zlib.crc32(raw[9:-4]) != stored_crc:
        copier.report.lost_attachments.append(f"{attachment.name} (fails its CRC check)")
        return
    copier.writer.add_attachment(attachment.create_time, attachment.log_time, attachment.name,
                                 attachment.media_type, attachment.data)
    copier.report.attachments.append(attachment.name)


def _describe_stop(source: BinaryIO, start: int, error: Exception) -> str:
    source.seek(start)
    head = source.read(9)
    if len(head) < 9:
        return "the file ends there" if not head else "the file ends inside a record header"
    opcode, length = RECORD_HEADER.unpack(head)
    try:
        kind = Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"unknown record opcode {opcode:#04x} (garbage from there on)"
    return f"a {kind} record of {length} bytes is cut or unreadable ({error or 'cut'})"


def _copy_cut_chunk(source: BinaryIO, start: int, copier: _Copier) -> None:
    """Copy the complete records at the start of a chunk cut by the end of the file."""
    source.seek(start)
    head = source.read(_CHUNK_FIXED.size)
    if len(head) < _CHUNK_FIXED.size or head[0] != Opcode.CHUNK:
        return
    *_, name_length = _CHUNK_FIXED.unpack(head)
    compression = source.read(name_length).decode("ascii", "replace")
    length_field = source.read(8)
    if len(length_field) < 8:
        return
    (data_length,) = struct.unpack("<Q", length_field)
    data = source.read()[:data_length]  # the rest of the file: the cut chunk, maybe garbage
    if compression == "":
        prefix = data
    elif compression == "zstd":
        prefix = _zstd_prefix(data)
    else:
        return
    whole = _whole_records_length(prefix)
    if not whole:
        return
    partial = Chunk(compression="", data=prefix[:whole], message_start_time=0,
                    message_end_time=0, uncompressed_crc=0, uncompressed_size=whole)
    before = copier.report.messages
    copier.copy_chunk(breakup_chunk(partial))
    copier.report.partial_chunk_messages = copier.report.messages - before


def _zstd_prefix(data: bytes) -> bytes:
    """What a zstd stream cut (or spoiled) at some byte decodes to before that byte."""
    decompressor = zstandard.ZstdDecompressor().decompressobj()
    out = []
    for at in range(0, len(data), _ZSTD_PIECE):
        try:
            out.append(decompressor.decompress(data[at:at + _ZSTD_PIECE]))
        except zstandard.ZstdError:
            break
    return b"".join(out)


def _whole_records_length(records: bytes) -> int:
    """Length of the run of complete records at the start of ``records``."""
    at = 0
    while at + RECORD_HEADER.size <= len(records):
        _, length = RECORD_HEADER.unpack_from(records, at)
        if at + RECORD_HEADER.size + length > len(records):
            break
        at += RECORD_HEADER.size + length
    return at
