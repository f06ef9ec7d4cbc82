"""The recording an importer writes, opened and closed the same way for every format: the
output file's rules (``output_file``), the importers' chunking, the rig, then ``/tf_static``
and the import's notes at its start, and the import's counts as its metadata at its end."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from dflog.recording import contract
from dflog.recording.messages import INFO, Message, TFMessage
from dflog.recording.writer import IMPORTED_CHUNK_BYTES, IMPORTED_CHUNK_SPAN_NS, RecordingWriter
from dflog.world.output_files import output_file
from dflog.world.rig import Rig
from recorders.importers import ImportSelection, ImportSummary


class ImportedRecording:
    """The writer of an import: each message written is counted in the summary's ``written``."""

    def __init__(self, writer: RecordingWriter, summary: ImportSummary) -> None:
        self._writer, self._summary = writer, summary

    def write(self, topic: str, message: Message, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """``RecordingWriter.write``, counted."""
        self._writer.write(topic, message, log_time_ns, publish_time_ns)
        self._summary.written[topic] += 1


@contextmanager
def imported_recording(out_path: str | os.PathLike[str], force: bool, session: dict[str, str],
                       rig: Rig, static: TFMessage, start_ns: int, selection: ImportSelection,
                       summary: ImportSummary) -> Iterator[ImportedRecording]:
    """Open the recording of an import at ``out_path`` (``force``: replace a file there) with
    its ``session`` and ``rig``; write ``static`` (``/tf_static``) and the summary's notes (as
    ``/events``) at ``start_ns`` when the selection keeps them, yield the writer for the
    readings, then store the summary's counts (metadata ``dflog.import``)."""
    with output_file(Path(out_path), force) as partial, \
            RecordingWriter(partial, session=session, rig_text=rig.to_toml(),
                            chunk_span_ns=IMPORTED_CHUNK_SPAN_NS,
                            chunk_bytes=IMPORTED_CHUNK_BYTES) as writer:
        if selection.keeps(contract.TF_STATIC, start_ns):
            writer.write(contract.TF_STATIC, static, start_ns)
            summary.written[contract.TF_STATIC] += 1
        for note in summary.notes:
            if selection.keeps(contract.EVENTS, start_ns):
                writer.event(start_ns, INFO, contract.IMPORT_EVENT, note)
                summary.written[contract.EVENTS] += 1
        yield ImportedRecording(writer, summary)
        writer.add_metadata(contract.IMPORT_METADATA, summary.metadata())
