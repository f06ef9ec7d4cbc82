"""Where drivers put what they read and what went wrong (:class:`Sink`), and what the session
expects of a driver (:class:`Driver`).

A driver publishes messages with the host time they arrived (the recording's ``log_time``) and
reports events by kind. The session recorder turns an event into an ``rcl_interfaces/msg/Log``
on ``/events`` named ``dflog.driver.<source>`` whose text starts with the kind
(``checksum: ...``, ``resync: ...``, ``disconnect: ...``, ``reconnect: ...``, ``clock: ...``).
``log`` writes a Log with any name (``dflog.station`` ``begin 3``, for instance).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Protocol

from dflog.recording.messages import INFO, WARN, Message

# kinds the status line counts as errors, resyncs and reconnects
ERROR_KINDS = frozenset({"checksum", "device", "stall", "timeout", "clock"})
RESYNC_KINDS = frozenset({"resync"})
RECONNECT_KINDS = frozenset({"reconnect"})


class Sink(Protocol):
    def publish(self, topic: str, message: Message, log_time_ns: int) -> None:
        """One message, received at host time ``log_time_ns``."""

    def event(self, source: str, kind: str, text: str, level: int = WARN) -> None:
        """Something a driver saw happen (``source`` is the sensor's name)."""

    def log(self, name: str, text: str, level: int = INFO) -> None:
        """A Log named ``name`` on /events, now."""


class Driver(Protocol):
    """What the session recorder runs: every device driver and pose source."""

    def connect(self) -> dict[str, str]:
        """Bring the device up (DflogError naming the port when it is wrong); returns what
        identifies it, as session metadata."""

    def run(self, stop: threading.Event) -> None:
        """Read until ``stop`` is set, riding out faults and unplugs."""

    def close(self) -> None:
        """Release the port."""


@dataclass
class CollectingSink:
    """A sink that keeps everything in memory (device checks, tests)."""

    messages: list[tuple[str, Message, int]] = field(default_factory=list)
    events: list[tuple[str, str, str, int]] = field(default_factory=list)
    logs: list[tuple[str, str, int]] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def publish(self, topic: str, message: Message, log_time_ns: int) -> None:
        with self._lock:
            self.messages.append((topic, message, log_time_ns))

    def event(self, source: str, kind: str, text: str, level: int = WARN) -> None:
        with self._lock:
            self.events.append((source, kind, text, level))

    def log(self, name: str, text: str, level: int = INFO) -> None:
        with self._lock:
            self.logs.append((name, text, level))

    def kinds(self) -> list[str]:
        with self._lock:
            return [kind for _, kind, _, _ in self.events]

    def on(self, topic: str) -> list[Message]:
        with self._lock:
            return [message for name, message, _ in self.messages if name == topic]
