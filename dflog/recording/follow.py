"""Follow a recording while another process writes it: each record is read as soon as it is
whole on disk, so a live view sees every chunk the moment the recorder closes it (at least once
a second, ``dflog.recording.writer``).

A live session is written to ``REC.<id>.partial`` beside ``REC`` and renamed to ``REC`` when it
is finished, while its writer holds an flock on ``.REC.lock`` (``output_files.output_lock``). So
``FollowedRecording(REC)`` follows, in this order: the partial file of a writer that holds the
lock; else ``REC`` itself; else the newest partial file (a writer that died). The file stays
open across the final rename, so following never loses the file it reads.

The follower ends when it reads the end of the data section (the writer finished), or when the
writer no longer holds the lock and nothing more has been written (it was killed): then
``stopped`` says where the readable data ends. Records are parsed by ``mcap``'s stream reader
one whole record at a time (chunks decompressed and CRC-checked), so a half-written record at
the end of the file is simply not read yet.
"""

from __future__ import annotations

import fcntl
import io
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from dflog.errors import RecordingError
from dflog.recording.contract import BLUEPRINT_ATTACHMENT, RIG_METADATA
from dflog.recording.mcap_layout import MAGIC
from dflog.world.files import check_regular
from dflog.world.output_files import lock_file

_RECORD_HEADER = struct.Struct("<BQ")  # opcode, record length
READ_LIMIT = 64 * 2**20  # bytes read per poll at most: a long file is caught up in steps


@dataclass(frozen=True)
class FollowedMessage:
    """One message as it was written: its topic, schema name, times and CDR payload."""

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def partial_files(path: Path) -> list[Path]:
    """The live writers' files of ``path`` (``NAME.<id>.partial``), newest first."""
    found = [p for p in path.parent.glob(f"{path.name}.*.partial") if p.is_file()]
    return sorted(found, key=lambda p: p.stat().st_mtime_ns, reverse=True)


def writer_holds(path: Path) -> bool:
    """Whether a dflog writer holds the output lock of ``path`` right now."""
    try:
        fd = os.open(lock_file(path), os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def find_followed(path: Path) -> Path | None:
    """The file that holds ``path``'s data now (see the module docstring), None if none yet."""
    partials = partial_files(path)
    if partials and writer_holds(path):
        return partials[0]
    if path.exists():
        check_regular(path, "recording")
        return path
    return partials[0] if partials else None


class FollowedRecording:
    """A recording read record by record as it grows; ``poll()`` returns the new messages.

    ``rig_toml`` and ``blueprint_toml`` are set when their records are read (a dflog writer
    puts them before the first chunk); ``finished`` once the data section's end is read;
    ``stopped`` (a sentence) when the writer died before finishing.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        file = find_followed(self.path)
        if file is None:
            raise RecordingError(f"{self.path}: no such recording, and no dflog writer is "
                                 f"writing it (no {self.path.name}.<id>.partial beside it)")
        self.file_path = file
        self._file = open(file, "rb")  # noqa: SIM115 - closed in close()
        self._offset = 0
        self._buffer = b""
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, int]] = {}  # id -> (topic, schema id)
        self.metadata: dict[str, dict[str, str]] = {}
        self.rig_toml: str | None = None
        self.blueprint_toml: str | None = None
        self.finished = False
        self.stopped: str | None = None
        self.messages_read = 0
        self.last_log_time_ns: int | None = None

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> FollowedRecording:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def writing(self) -> bool:
        """Whether the writer still holds the recording's lock."""
        return writer_holds(self.path)

    def poll(self) -> list[FollowedMessage]:
        """The messages of every record made whole since the last poll (in file order)."""
        if self.finished or self.stopped:
            return []
        alive = self.writing  # asked first: what it wrote before letting go is read below
        messages = list(self._read_whole_records())
        if not messages and not alive and not self.finished and not self._more_on_disk():
            self.stopped = self._stop_sentence()
        return messages

    def _more_on_disk(self) -> bool:
        return os.fstat(self._file.fileno()).st_size > self._offset + len(self._buffer)

    def _stop_sentence(self) -> str:
        until = ("no message" if self.last_log_time_ns is None
                 else f"the last complete chunk (log time {self.last_log_time_ns / 1e9:.3f} s)")
        cut = len(self._buffer)
        return (f"{self.file_path.name}: the writer stopped without finishing the file; the "
                f"view ends at {until}" + (f", {cut} bytes after it are cut" if cut else "")
                + f"; `dflog recover {self.file_path} REC.mcap` makes it a valid recording")

    def _read_whole_records(self) -> Iterator[FollowedMessage]:
        self._file.seek(self._offset + len(self._buffer))
        self._buffer += self._file.read(READ_LIMIT)
        view = memoryview(self._buffer)
        at = 0
        if self._offset == 0:
            if len(view) < len(MAGIC):
                return
            if bytes(view[:len(MAGIC)]) != MAGIC:
                raise RecordingError(f"{self.file_path}: not an MCAP file (no magic at byte 0)")
            at = len(MAGIC)
        while len(view) - at >= _RECORD_HEADER.size:
            _, length = _RECORD_HEADER.unpack_from(view, at)
            end = at + _RECORD_HEADER.size + length
            if end > len(view):
                break
            yield from self._records(bytes(view[at:end]), self._offset + at)
            at = end
            if self.finished:
                break
        view.release()
        self._offset += at
        self._buffer = self._buffer[at:]

    def _records(self, blob: bytes, offset: int) -> Iterator[FollowedMessage]:
        reader = StreamReader(io.BytesIO(blob), skip_magic=True, validate_crcs=True)
        records = reader.records
        while True:
            try:
                record = next(records)
            except (StopIteration, EndOfFile):
                return
            except (McapError, ValueError, struct.error) as error:
                raise RecordingError(f"{self.file_path}: the record at byte {offset} is "
                                     f"corrupt ({error})") from None
            if isinstance(record, Message):
                topic, schema_id = self.channels.get(record.channel_id, ("", 0))
                if not topic:
                    raise RecordingError(f"{self.file_path}: a message at byte {offset} is on "
                                         f"channel {record.channel_id}, which no record "
                                         "before it defines")
                self.messages_read += 1
                self.last_log_time_ns = record.log_time
                yield FollowedMessage(topic, self.schemas.get(schema_id, ""), record.log_time,
                                      record.publish_time, record.data)
            elif isinstance(record, Schema):
                self.schemas[record.id] = record.name
            elif isinstance(record, Channel):
                self.channels[record.id] = (record.topic, record.schema_id)
            elif isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
                if record.name == RIG_METADATA:
                    self.rig_toml = record.metadata.get("toml")
            elif isinstance(record, Attachment) and record.name == BLUEPRINT_ATTACHMENT:
                self.blueprint_toml = record.data.decode("utf-8", "replace")
            elif isinstance(record, DataEnd | Footer):
                self.finished = True
                return
