"""The session recorder: every device of a rig at once, on one host clock, into one recording.

Each device has a thread running its driver; drivers publish into a queue that one writer thread
drains into a live :class:`~dflog.recording.writer.RecordingWriter` (chunks fsync'ed every
second). Log times are host arrival times (never decreasing per channel), header stamps the
devices' own times mapped onto the host clock. Faults become events on ``/events``:
``dflog.driver.<sensor>`` (``checksum: ...``, ``resync: ...``, ``disconnect: ...``,
``reconnect: ...``), and ``dflog.recorder`` for the session itself (start, stop and why, the
emulators' counts).

The session ends after ``duration``, after the last station, on Ctrl-C or SIGTERM, or when the
disk is full; in every case the file is closed properly. Disk space: the recorder keeps
``RESERVE_BYTES`` allocated ahead of the end of the file (``fallocate`` without changing its
size), so when the disk fills the rest of the session and the file's index still fit; it stops
as soon as it cannot renew that reserve, and releases what is left when the file is closed.

A rig whose transports name ``emulator:<device>`` ports is recorded from device emulators that
the session starts in a process of their own (:mod:`recorders.emulators.runner`).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import math
import os
import queue
import signal
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.live import Live
from rich.table import Table

from dflog import __version__
from dflog.errors import DflogError
from dflog.recording.contract import EVENTS, RECORDER_EVENT, TF, TF_STATIC, driver_event
from dflog.recording.messages import ERROR, INFO, WARN, Message, PoseStamped
from dflog.recording.transforms import pose_transform, static_transforms
from dflog.recording.writer import RecordingWriter
from dflog.world.files import read_text
from dflog.world.output_files import output_file
from dflog.world.rig import Rig, load_rig
from recorders.drivers.clock import host_time_ns
from recorders.drivers.maxsonar import open_ring
from recorders.drivers.odometry import StationsPrompt
from recorders.drivers.registry import DeviceContext, open_laser, open_pose_source
from recorders.drivers.sink import ERROR_KINDS, RECONNECT_KINDS, RESYNC_KINDS, Driver
from recorders.emulators.options import uses_emulators
from recorders.emulators.process import EmulatorProcess
from recorders.rigs import EMULATED

EMULATED_RIG = EMULATED
RESERVE_BYTES = 32 << 20
STATUS_PERIOD_S = 0.25
RECORDER = RECORDER_EVENT


# --- the sink the drivers write into --------------------------------------------------------

class SessionSink:
    """Queues messages and events for the writer thread and counts them for the status."""

    def __init__(self) -> None:
        self.items: queue.SimpleQueue[tuple] = queue.SimpleQueue()
        self.messages: Counter[str] = Counter()
        self.kinds: Counter[str] = Counter()
        self._lock = threading.Lock()

    def publish(self, topic: str, message: Message, log_time_ns: int) -> None:
        self.items.put((topic, message, log_time_ns))
        with self._lock:
            self.messages[topic] += 1

    def event(self, source: str, kind: str, text: str, level: int = WARN) -> None:
        with self._lock:
            self.kinds[kind] += 1
        self.log(driver_event(source), f"{kind}: {text}", level)

    def log(self, name: str, text: str, level: int = INFO) -> None:
        self.items.put((EVENTS, (level, name, text), host_time_ns()))

    def counts(self) -> tuple[dict[str, int], dict[str, int]]:
        with self._lock:
            return dict(self.messages), dict(self.kinds)


class WriterThread(threading.Thread):
    """Drains the sink into the recording; remembers a write failure instead of raising it.

    Each pose on ``pose_topic`` (the rig's odometry channel, the pose the analysis maps with)
    is followed by its ``/tf`` (pose frame -> ``base_frame``) at the same log time. It is made
    here, in the one thread that writes, rather than by the drivers: it costs no queue item,
    and it takes the pose's log time after that is kept from going backwards.

    ``written`` counts what reached the recording, per topic."""

    _END = object()

    def __init__(self, writer: RecordingWriter, sink: SessionSink,
                 on_failure: Callable[[str], None], pose_topic: str | None = None,
                 base_frame: str = "base_link") -> None:
        super().__init__(name="recording writer", daemon=True)
        self.writer = writer
        self.sink = sink
        self.on_failure = on_failure
        self.pose_topic = pose_topic
        self.base_frame = base_frame
        self.failure: str | None = None
        self.written: Counter[str] = Counter()
        self._last: dict[str, int] = {}

    def run(self) -> None:
        while (item := self.sink.items.get()) is not self._END:
            if self.failure is not None:
                continue  # nothing more is written, but the queue is emptied to its end
            topic, payload, log_time = item
            # events come from many threads: keep their log times from going backwards
            log_time = max(log_time, self._last.get(topic, 0))
            self._last[topic] = log_time
            try:
                if topic == EVENTS:
                    level, name, text = payload
                    self.writer.event(log_time, level, name, text)
                else:
                    self.writer.write(topic, payload, log_time)
                self.written[topic] += 1
                if topic == self.pose_topic and isinstance(payload, PoseStamped):
                    self.writer.write(TF, pose_transform(payload, self.base_frame), log_time,
                                      publish_time_ns=payload.stamp_ns)
                    self.written[TF] += 1
            except (OSError, DflogError) as error:
                self.failure = _describe_write_failure(error)
                self.on_failure(self.failure)

    def finish(self) -> None:
        self.sink.items.put(self._END)
        self.join()


def _describe_write_failure(error: Exception) -> str:
    cause = error if isinstance(error, OSError) else error.__cause__
    if isinstance(cause, OSError) and cause.errno == errno.ENOSPC:
        return "disk full: no space left to write the recording"
    return f"writing the recording failed: {error}"


# --- disk space ------------------------------------------------------------------------------

_FALLOC_KEEP_SIZE = 1
_libc_name = ctypes.util.find_library("c")
_libc = ctypes.CDLL(_libc_name, use_errno=True) if _libc_name else None


def reserve_space(fd: int, offset: int, length: int) -> None:
    """Allocate ``length`` bytes at ``offset`` without changing the file size (Linux fallocate
    with FALLOC_FL_KEEP_SIZE); OSError (ENOSPC when the disk is full, EOPNOTSUPP elsewhere)."""
    function = getattr(_libc, "fallocate", None)
    if function is None:
        raise OSError(errno.EOPNOTSUPP, "fallocate is not available")
    function.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
    if function(fd, _FALLOC_KEEP_SIZE, offset, length) != 0:
        code = ctypes.get_errno()
        raise OSError(code, os.strerror(code))


class DiskGuard:
    """Keeps ``reserve`` bytes allocated beyond the end of the recording (see module doc)."""

    def __init__(self, path: Path, reserve: int = RESERVE_BYTES) -> None:
        self.path = path
        self.reserve = reserve
        self._fd = os.open(path, os.O_WRONLY)
        self._reserved_to = 0
        self._fallocate = True

    def check(self) -> str | None:
        """Renew the reserve; a reason to stop when the disk cannot hold it any more."""
        size = os.fstat(self._fd).st_size
        if self._fallocate:
            if self._reserved_to - size >= self.reserve // 2:
                return None
            try:
                reserve_space(self._fd, size, self.reserve)
                self._reserved_to = size + self.reserve
                return None
            except OSError as error:
                if error.errno == errno.ENOSPC:
                    return (f"disk full: fewer than {self.reserve >> 20} MiB left beside "
                            f"{self.path.name}")
                self._fallocate = False  # e.g. a filesystem without fallocate
        stats = os.statvfs(self.path)
        if stats.f_bavail * stats.f_frsize < self.reserve:
            return f"disk nearly full: fewer than {self.reserve >> 20} MiB left"
        return None

    def close(self) -> None:
        """Give back the allocation beyond the end of the finished file."""
        with contextlib.suppress(OSError):
            os.ftruncate(self._fd, os.fstat(self._fd).st_size)
        os.close(self._fd)


# --- the devices -----------------------------------------------------------------------------

@dataclass
class Device:
    """One driver and the thread that runs it."""

    name: str
    driver: Driver
    thread: threading.Thread | None = None


def build_devices(rig: Rig, sink: SessionSink, aliases: dict[str, str],
                  stations: Path | None, say: Callable[[str], None]) -> list[Device]:
    """The drivers of the rig's devices (not yet connected), as the device registry
    (``recorders.drivers.registry``) opens them."""
    context = DeviceContext(sink, aliases, stations, say)
    devices = []
    if rig.laser is not None:
        devices.append(Device("laser", open_laser(rig.laser, context)))
    if rig.sonars:
        devices.append(Device("sonar", open_ring(rig, sink, aliases)))
    devices.append(Device("pose", open_pose_source(rig.odometry, context)))
    return devices


def _run_driver(device: Device, stop: threading.Event, sink: SessionSink) -> None:
    try:
        device.driver.run(stop)
    except Exception as error:  # a driver bug must not take the session down with it
        sink.log(RECORDER, f"{device.name} driver stopped: {type(error).__name__}: {error}",
                 ERROR)


# --- the status line -------------------------------------------------------------------------

class Status:
    """Per-channel rates over the last two seconds, fault counts, file size, elapsed time."""

    def __init__(self, sink: SessionSink, path: Path) -> None:
        self.sink = sink
        self.path = path
        self.started = time.monotonic()
        self._history: deque[tuple[float, dict[str, int]]] = deque()

    def table(self) -> Table:
        now = time.monotonic()
        messages, kinds = self.sink.counts()
        self._history.append((now, messages))
        while len(self._history) > 2 and now - self._history[1][0] >= 2.0:
            self._history.popleft()
        then, before = self._history[0]
        span = max(now - then, 1e-9)
        table = Table(box=None, title=self.summary_line(kinds), title_justify="left")
        table.add_column("channel")
        table.add_column("messages", justify="right")
        table.add_column("rate", justify="right")
        for topic in sorted(messages):
            rate = (messages[topic] - before.get(topic, 0)) / span if now > then else 0.0
            table.add_row(topic, f"{messages[topic]:,}", f"{rate:6.1f} Hz")
        return table

    def summary_line(self, kinds: dict[str, int]) -> str:
        errors = sum(count for kind, count in kinds.items() if kind in ERROR_KINDS)
        resyncs = sum(count for kind, count in kinds.items() if kind in RESYNC_KINDS)
        reconnects = sum(count for kind, count in kinds.items() if kind in RECONNECT_KINDS)
        size = self.path.stat().st_size if self.path.exists() else 0
        return (f"recording {self.path.name}  {time.monotonic() - self.started:7.1f} s  "
                f"{size / 1e6:7.2f} MB  errors {errors}  resyncs {resyncs}  "
                f"reconnects {reconnects}")


# --- the session -----------------------------------------------------------------------------

@dataclass
class SessionSummary:
    """What a recorded session holds and why it stopped."""

    path: Path
    duration_s: float
    stop_reason: str
    messages: dict[str, int]  # written per topic (/events aside)
    events: dict[str, int]  # driver events per kind (checksum, resync, reconnect...)
    size_bytes: int
    emulator_stats: dict[str, dict[str, int]] = field(default_factory=dict)
    cpu_s: float = 0.0  # process CPU time while recording
    signal: int | None = None  # the signal that stopped the session (Ctrl-C: SIGINT), if one

    def lines(self) -> list[str]:
        lines = [f"recorded {self.path} ({self.size_bytes / 1e6:.2f} MB, "
                 f"{self.duration_s:.1f} s): {self.stop_reason}"]
        lines += [f"  {topic:<18} {count:>8,} messages" for topic, count
                  in sorted(self.messages.items())]
        if self.events:
            lines.append("  events: " + ", ".join(f"{kind} {count}" for kind, count
                                                  in sorted(self.events.items())))
        return lines


class _Emulators:
    """The emulators of a rig: in a child process, or (tests) in this one."""

    def __init__(self, rig: Rig, rig_path: Path, in_process: bool) -> None:
        self._set = self._process = None
        if in_process:
            from recorders.emulators.runner import EmulatorSet, emulation_metadata

            self._set = EmulatorSet(rig)
            self.ports = self._set.start()
            self.blueprint = self._set.blueprint
            self.metadata = emulation_metadata(rig, self.blueprint)
        else:
            self._process = EmulatorProcess(rig_path)
            self.ports = self._process.ports
            self.blueprint = self._process.blueprint
            self.metadata = self._process.metadata

    def pause(self) -> dict[str, dict[str, int]]:
        if self._set is not None:
            return self._set.pause()
        assert self._process is not None
        return self._process.pause()

    def stop(self) -> None:
        if self._set is not None:
            self._set.stop()
        if self._process is not None:
            self._process.stop()


class Stopper:
    """Why and when the session stops: the first reason given wins."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.reason = ""
        self.signal: int | None = None

    def __call__(self, why: str, signal_number: int | None = None) -> None:
        if not self.reason:
            self.reason, self.signal = why, signal_number
        self.event.set()


def record(rig_path: str | os.PathLike[str], out: str | os.PathLike[str], *,
           duration: float | None = None,
           stations: str | os.PathLike[str] | None = None, console: Console | None = None,
           show_status: bool = True, emulators_in_process: bool = False,
           reserve_bytes: int = RESERVE_BYTES, force: bool = False) -> SessionSummary:
    """Record a session from the rig's devices into ``out`` (see the module docstring).

    The session is written to ``OUT.<id>.partial`` beside ``out`` and renamed to ``out`` when
    the file is finished; a crash leaves the partial file for ``dflog recover``. An existing
    ``out`` is replaced only with ``force``.
    """
    rig_path, out = Path(rig_path), Path(out)
    if duration is not None and not 0 < duration < math.inf:
        raise DflogError(f"--duration {duration}: expected a positive, finite number of seconds")
    rig = load_rig(rig_path)
    rig_text = read_text(rig_path, "rig")
    console = console or Console(stderr=True)
    stopper = Stopper()
    with _signals(stopper), output_file(out, force, live=True) as partial:
        emulators = _Emulators(rig, rig_path, emulators_in_process) if uses_emulators(rig) \
            else None
        try:
            summary = _record(rig, rig_text, rig_path, partial, duration,
                              Path(stations) if stations else None, console, show_status,
                              emulators, reserve_bytes, stopper)
        finally:
            if emulators is not None:
                emulators.stop()
    summary.path = out
    return summary


def _record(rig: Rig, rig_text: str, rig_path: Path, out: Path, duration: float | None,
            stations: Path | None, console: Console, show_status: bool,
            emulators: _Emulators | None, reserve_bytes: int,
            stopper: Stopper) -> SessionSummary:
    sink = SessionSink()
    aliases = emulators.ports if emulators else {}
    devices = build_devices(rig, sink, aliases, stations, lambda text: console.print(text))
    identity: dict[str, str] = {}
    try:
        for device in devices:
            identity.update(device.driver.connect())
        writer = RecordingWriter(out, session=_session(rig, rig_path, stations, emulators,
                                                       identity),
                                 rig_text=rig_text,
                                 blueprint=emulators.blueprint if emulators else None,
                                 live=True)
    except DflogError:
        for device in devices:
            device.driver.close()
        raise

    start_ns = host_time_ns()
    guard = DiskGuard(out, reserve_bytes)
    writer_thread = WriterThread(writer, sink, stopper, rig.odometry.topic, rig.base_frame)
    writer_thread.start()
    sink.publish(TF_STATIC, static_transforms(rig, start_ns), start_ns)
    sink.log(RECORDER, f"session started: {', '.join(d.name for d in devices)}")
    for device in devices:
        device.thread = threading.Thread(target=_run_driver,
                                         args=(device, stopper.event, sink),
                                         name=f"driver {device.name}", daemon=True)
        device.thread.start()
    cpu_before = time.process_time()
    status = Status(sink, out)
    finished = next((d.driver.finished for d in devices
                     if isinstance(d.driver, StationsPrompt)), None)
    _wait(stopper, duration, status, console, show_status, guard, finished)
    emulator_stats = _stop_devices(devices, stopper.event, sink, emulators)
    cpu_s = time.process_time() - cpu_before
    elapsed = time.monotonic() - status.started
    failed = writer_thread.failure is not None or stopper.reason.startswith("disk")
    sink.log(RECORDER, f"session stopped after {elapsed:.1f} s: {stopper.reason}",
             ERROR if failed else INFO)
    writer_thread.finish()
    try:
        writer.close()
    except (OSError, DflogError) as error:
        raise DflogError(f"{out}: {stopper.reason}; the file could not be finished ({error}): "
                         f"free some space and run `dflog recover {out} REC.mcap`") from None
    finally:
        guard.close()
    written = {topic: count for topic, count in writer_thread.written.items()
               if topic != EVENTS}
    return SessionSummary(out, elapsed, stopper.reason, written, sink.counts()[1],
                          out.stat().st_size, emulator_stats, cpu_s, stopper.signal)


def _session(rig: Rig, rig_path: Path, stations: Path | None, emulators: _Emulators | None,
             identity: dict[str, str]) -> dict[str, str]:
    """The session metadata: what recorded, with which rig and devices, when."""
    now = host_time_ns()
    session = {"source": "recorder", "mode": "emulated" if emulators else "hardware",
               "software_version": f"dflog {__version__}", "rig": rig.name,
               "rig_file": rig_path.name, "start_time_ns": str(now),
               "start_time": str(np.datetime64(now, "ns").astype("datetime64[ms]")) + "Z",
               "pose_source": "stations" if stations else rig.odometry.source, **identity}
    if emulators is not None:
        session.update(emulators.metadata)
        session.update({f"port.{alias}": path for alias, path in emulators.ports.items()})
    return session


def _stop_devices(devices: list[Device], stop: threading.Event, sink: SessionSink,
                  emulators: _Emulators | None) -> dict[str, dict[str, int]]:
    """Pause the emulators (their counts are then final), then stop every driver thread; a
    driver reads what is still in flight before it returns."""
    emulator_stats: dict[str, dict[str, int]] = {}
    if emulators is not None:
        try:
            emulator_stats = emulators.pause()
        except (DflogError, OSError) as error:  # they were stopped from outside: finish anyway
            sink.log(RECORDER, f"the emulators stopped before the session ({error})", WARN)
    if emulator_stats:
        sink.log(RECORDER, "emulators emitted: " + "; ".join(
            f"{name} " + " ".join(f"{key}={value}" for key, value in sorted(stats.items()))
            for name, stats in sorted(emulator_stats.items())))
    stop.set()
    for device in devices:
        if device.thread is not None:
            device.thread.join(timeout=5.0)
    return emulator_stats


def _wait(stopper: Stopper, duration: float | None, status: Status, console: Console,
          show_status: bool, guard: DiskGuard, finished: threading.Event | None) -> None:
    """Refresh the status until something stops the session."""
    deadline = None if duration is None else time.monotonic() + duration
    live = Live(status.table(), console=console, refresh_per_second=4, transient=False) \
        if show_status and console.is_terminal else contextlib.nullcontext()
    with live:
        while not stopper.event.wait(STATUS_PERIOD_S):
            if deadline is not None and time.monotonic() >= deadline:
                stopper(f"duration of {duration:g} s reached")
            elif finished is not None and finished.is_set():
                stopper("all stations done")
            elif (full := guard.check()) is not None:
                stopper(full)
            if isinstance(live, Live):
                live.update(status.table())


@contextlib.contextmanager
def _signals(stopper: Stopper):
    """Ctrl-C and SIGTERM stop the session cleanly instead of killing it (handlers can only be
    installed from the main thread; elsewhere the signals keep their defaults)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handlers = {signal.SIGINT: "stopped by Ctrl-C", signal.SIGTERM: "stopped by SIGTERM"}
    previous = {number: signal.signal(number, lambda *_, why=why, n=number: stopper(why, n))
                for number, why in handlers.items()}
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def record_emulated(out: str | os.PathLike[str], duration: float, force: bool = False) -> Path:
    """Record ``duration`` seconds of the emulated rig (``recorders/rigs/emulated.toml``)."""
    summary = record(EMULATED_RIG, out, duration=duration, show_status=False, force=force)
    return summary.path
