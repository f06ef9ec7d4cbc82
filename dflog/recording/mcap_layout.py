"""The few MCAP byte layouts dflog reads or sizes itself (the MCAP spec, little endian)."""

from __future__ import annotations

import struct
from pathlib import Path

from dflog.errors import RecordingError

MAGIC = b"\x89MCAP0\r\n"  # starts and ends every MCAP file
RECORD_HEADER = struct.Struct("<BQ")  # every record: opcode, length of what follows
# A Message record up to its payload: opcode, length, channel id, sequence, log and publish time.
MESSAGE_PREFIX = RECORD_HEADER.size + struct.calcsize("<HIQQ")


def check_magic(path: Path, head: bytes) -> None:
    """Refuse a file whose first bytes ``head`` are not the MCAP magic, saying what they are."""
    if head == MAGIC:
        return
    if head and MAGIC.startswith(head):
        raise RecordingError(f"{path}: the file ends after {len(head)} bytes, inside the MCAP "
                             "magic (cut before any record): nothing to read")
    raise RecordingError(f"{path}: not an MCAP file: it starts with bytes "
                         f"{head.hex(' ') or '(none: empty file)'}, expected the MCAP magic "
                         f"{MAGIC.hex(' ')}")
