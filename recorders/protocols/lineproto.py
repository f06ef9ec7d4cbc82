"""The ``$...*HH`` line framing of the sonar multiplexer and the odometry board.

A sentence is ``$`` + comma-separated fields + ``*`` + two upper-case hex digits + CR LF; the
digits are the XOR of every byte between ``$`` and ``*`` (as in NMEA 0183), so any single flipped
bit is caught. docs/protocols.md documents the sentences of each board.
"""

from __future__ import annotations

START = ord("$")
CHECK = ord("*")
HEX_DIGITS = b"0123456789ABCDEF"


class LineFormatError(ValueError):
    """A line that is not a ``$...*HH`` sentence."""


class LineChecksumError(LineFormatError):
    """A sentence whose checksum does not match its fields."""


def xor_checksum(body: bytes) -> int:
    value = 0
    for byte in body:
        value ^= byte
    return value


def encode_sentence(*fields: str | int) -> bytes:
    """``encode_sentence("R", 3, 45, 1200) == b"$R,3,45,1200*??\\r\\n"`` with the real sum."""
    body = ",".join(str(field) for field in fields).encode("ascii")
    return b"$" + body + b"*" + f"{xor_checksum(body):02X}".encode("ascii") + b"\r\n"


def decode_sentence(line: bytes) -> list[str]:
    """The fields of one line (without CR LF); the checksum is checked."""
    if len(line) < 4 or line[0] != START or line[-3] != CHECK:
        raise LineFormatError(f"{line[:40]!r} is not a $...*HH sentence")
    body = line[1:-3]
    digits = line[-2:]
    if not all(digit in HEX_DIGITS for digit in digits):  # int() would take " 0", "+0", "0_0"
        raise LineFormatError(f"{line[:40]!r}: checksum {digits!r} is not two upper-case hex "
                              "digits")
    found = int(digits, 16)
    expected = xor_checksum(body)
    if found != expected:
        raise LineChecksumError(f"{line[:40]!r}: checksum {found:02X}, expected {expected:02X}")
    try:
        return body.decode("ascii").split(",")
    except UnicodeDecodeError:
        raise LineFormatError(f"{line[:40]!r} holds non-ASCII bytes") from None


class LineFramer:
    """Splits a byte stream into lines at LF (CR stripped), bounding a line's length.

    ``drop_first``: the first line after opening a port may have started before we listened.
    """

    def __init__(self, terminator: bytes = b"\n", *, drop_first: bool = True,
                 limit: int = 4096) -> None:
        self._terminator = terminator
        self._buffer = bytearray()
        self._dropping = drop_first
        self._limit = limit
        self.discarded = 0  # bytes thrown away (the first partial frame, overlong lines)

    def feed(self, data: bytes) -> None:
        self._buffer += data
        if len(self._buffer) > self._limit and self._terminator not in self._buffer:
            self.discarded += len(self._buffer)
            self._buffer.clear()

    def next_line(self) -> bytes | None:
        while True:
            end = self._buffer.find(self._terminator)
            if end < 0:
                return None
            line = bytes(self._buffer[:end]).rstrip(b"\r")
            del self._buffer[:end + len(self._terminator)]
            if self._dropping:
                self._dropping = False
                self.discarded += end + len(self._terminator)
                continue
            return line

    def reset(self, *, drop_first: bool = True) -> None:
        self._buffer.clear()
        self._dropping = drop_first
