"""What every emulated device shares: its thread, output pacing, fault injection and clock.

A device answers what the driver writes (``receive``) and streams on its own schedule
(``tick``). Streamed frames pass through the :class:`FaultPlan` (flipped bytes, garbage before a
frame, a frame cut mid-line), which never touches the replies to commands, so bring-up stays
deterministic. Unplugs close the pseudo-terminal for a while and power the device up afresh.
``stats`` counts the intact frames emitted per channel and every fault injected, so a test or
benchmark can compare them with what the recorder wrote.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from dflog.errors import ConfigError
from recorders.emulators.pty import PtyPort

# bytes garbage is drawn from: no line ends and no frame starts, so garbage damages nothing but
# itself and the driver can always find the next frame
_GARBAGE_ALPHABET = np.array([b for b in range(0x20, 0x100)
                              if b not in b"$*R\x7f" and not 0x30 <= b <= 0x6F], np.uint8)
FAULT_KINDS = ("flip", "garbage", "cut")


@dataclass(frozen=True)
class FaultPlan:
    """Faults injected into streamed frames: every n-th frame (0 = never), and timed events."""

    flip_every: int = 0  # flip one bit of a checksummed byte
    garbage_every: int = 0  # random bytes before the frame
    cut_every: int = 0  # the frame stops mid-line and is never finished
    unplug_every_s: float = 0.0  # close the port this often...
    unplug_for_s: float = 1.0  # ...for this long, then power up again
    clock_jump_every_s: float = 0.0  # step the device clock this often...
    clock_jump_ms: int = 2000  # ...by this much

    @classmethod
    def from_table(cls, table: dict[str, Any], where: str) -> FaultPlan:
        known = {f.name: f.type for f in fields(cls)}
        values: dict[str, Any] = {}
        for key, value in table.items():
            if key not in known:
                raise ConfigError(f"{where}.{key}: unknown fault (known: {', '.join(known)})")
            if isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
                raise ConfigError(f"{where}.{key}: expected a number >= 0, got {value!r}")
            if known[key] == "int":
                if not float(value).is_integer():
                    raise ConfigError(f"{where}.{key}: expected a whole number, got {value!r}")
                value = int(value)
            values[key] = value
        return cls(**values)


class DeviceTimer:
    """A device's millisecond counter: starts at ``start_ms``, runs ``drift_ppm`` fast, can be
    reset (power-up, SCIP RS) and stepped (a clock-jump fault)."""

    def __init__(self, start_ms: int = 0, drift_ppm: float = 0.0) -> None:
        self.start_ms = start_ms
        self.rate = 1.0 + drift_ppm * 1e-6
        self.reset(start_ms)

    def reset(self, start_ms: int = 0) -> None:
        self._origin = time.monotonic()
        self._base_ms = start_ms

    def jump(self, ms: int) -> None:
        self._base_ms += ms

    def ms(self, at: float | None = None) -> int:
        """The counter at monotonic time ``at`` (now by default), unwrapped."""
        elapsed = (time.monotonic() if at is None else at) - self._origin
        return self._base_ms + int(elapsed * self.rate * 1000.0)


class EmulatedDevice:
    """Base of the emulators: a thread serving one :class:`PtyPort`.

    ``rate_scale`` speeds every schedule up (10 = ten times the real rates).
    """

    name = "device"

    def __init__(self, port: PtyPort, *, rate_scale: float = 1.0,
                 faults: FaultPlan | None = None, seed: int = 0) -> None:
        if rate_scale <= 0:
            raise ConfigError(f"rate_scale {rate_scale}: expected a positive factor")
        self.port = port
        self.rate_scale = rate_scale
        self.faults = faults or FaultPlan()
        self.rng = np.random.default_rng(seed)
        self.stats: Counter[str] = Counter()
        self._injected: deque[str] = deque()
        self._requests: deque[tuple[str, float]] = deque()  # handled by the device's thread
        self._frames = 0
        self._stop = threading.Event()
        self._paused = threading.Event()
        self._quiet = threading.Event()  # the device's thread has seen the pause
        self._thread: threading.Thread | None = None
        self._started = time.monotonic()
        self._unplug_until: float | None = None
        self._next_unplug: float | None = None
        self._next_jump: float | None = None

    # -- life cycle

    def start(self) -> None:
        self._started = time.monotonic()
        self._next_unplug = self._schedule(self.faults.unplug_every_s)
        self._next_jump = self._schedule(self.faults.clock_jump_every_s)
        self.power_up()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"emulator {self.name}")
        self._thread.start()

    def pause(self) -> None:
        """Stop streaming (the port stays open); returns once no frame is on its way out, so
        that the counts are final."""
        self._paused.set()
        if self._thread is not None and self._thread.is_alive():
            self._quiet.wait(timeout=5.0)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.port.close()

    def world_time(self, at: float | None = None) -> float:
        """Seconds of the emulated world since start (scaled by ``rate_scale``)."""
        return ((time.monotonic() if at is None else at) - self._started) * self.rate_scale

    def scaled(self, seconds: float) -> float:
        """A real-world duration at this emulator's pace."""
        return seconds / self.rate_scale

    # -- faults on demand (tests)

    def inject(self, kind: str) -> None:
        """Damage the next streamed frame with ``kind`` (flip, garbage or cut)."""
        if kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault {kind!r} (known: {', '.join(FAULT_KINDS)})")
        self._injected.append(kind)

    def unplug_for(self, seconds: float) -> None:
        """Pull the plug now; the device comes back (powered up afresh) after ``seconds``."""
        self._requests.append(("unplug", seconds))

    def jump_clock(self, ms: int) -> None:
        """Step the device clock by ``ms``."""
        self._requests.append(("jump", ms))

    # -- what subclasses provide

    timer: DeviceTimer

    def power_up(self) -> None:
        """Reset the device state (start and every replug)."""

    def receive(self, data: bytes, now: float) -> None:
        """Bytes the driver wrote."""

    def tick(self, now: float) -> float:
        """Stream what is due at ``now``; returns when to be called next (monotonic s)."""
        return now + 0.05

    def flip_positions(self, frame: bytes) -> np.ndarray:
        """Offsets in ``frame`` whose corruption the protocol can detect."""
        raw = np.frombuffer(frame, np.uint8)
        return np.flatnonzero((raw != 0x0A) & (raw != 0x0D))

    # -- output

    def reply(self, data: bytes) -> None:
        """An answer to a command: never damaged."""
        self.port.send(data)

    def stream(self, frame: bytes, channel: str) -> None:
        """A streamed frame on ``channel``, through the fault plan."""
        if self._paused.is_set():
            return
        self._frames += 1
        kind = self._injected.popleft() if self._injected else self._planned_fault()
        intact = True
        if kind == "flip":
            frame = self._flip(frame)
            intact = False
        elif kind == "garbage":
            frame = self._garbage() + frame
        elif kind == "cut":
            frame = frame[:int(self.rng.integers(1, len(frame) - 1))]
            intact = False
        if kind is not None:
            self.stats[kind] += 1
        if not self.port.send(frame):
            self.stats["overrun"] += 1
        elif intact:
            self.stats[channel] += 1

    def _planned_fault(self) -> str | None:
        plan = self.faults
        for kind, every in (("flip", plan.flip_every), ("garbage", plan.garbage_every),
                            ("cut", plan.cut_every)):
            if every and self._frames % every == 0:
                return kind
        return None

    def _flip(self, frame: bytes) -> bytes:
        damaged = bytearray(frame)
        positions = self.flip_positions(frame)
        at = int(positions[self.rng.integers(len(positions))])
        damaged[at] ^= 1 << int(self.rng.integers(0, 6))
        if damaged[at] in (0x0A, 0x0D):  # keep the framing: the fault is one damaged frame
            damaged[at] ^= 0x40
        return bytes(damaged)

    def _garbage(self) -> bytes:
        count = int(self.rng.integers(3, 40))
        return _GARBAGE_ALPHABET[self.rng.integers(0, len(_GARBAGE_ALPHABET), count)].tobytes()

    # -- the loop

    def _schedule(self, every: float) -> float | None:
        return time.monotonic() + self.scaled(every) if every else None

    def _run(self) -> None:
        due = time.monotonic()
        while not self._stop.is_set():
            if self._paused.is_set():
                self._quiet.set()
            now = time.monotonic()
            if self._timed_faults(now):
                time.sleep(0.01)
                continue
            # while bytes wait for the driver, come back soon to hand them over
            wait = 0.002 if self.port.pending else 0.05
            data = self.port.read(min(max(due - now, 0.0), wait))
            now = time.monotonic()
            if data:
                self.receive(data, now)
            if now >= due or data:
                due = self.tick(now)
            self.port.flush()

    def _timed_faults(self, now: float) -> bool:
        """Unplugs, replugs and clock jumps, planned or requested; True while unplugged."""
        while self._requests:
            kind, value = self._requests.popleft()
            if kind == "unplug":
                self._unplug(now, value)
            else:
                self._jump(int(value))
        if self._next_unplug is not None and now >= self._next_unplug:
            self._next_unplug = now + self.scaled(self.faults.unplug_every_s)
            self._unplug(now, self.faults.unplug_for_s)
        if self._next_jump is not None and now >= self._next_jump:
            self._next_jump = now + self.scaled(self.faults.clock_jump_every_s)
            self._jump(self.faults.clock_jump_ms)
        if self._unplug_until is None:
            return False
        if now < self._unplug_until:
            return True
        self._unplug_until = None
        self.port.plug()
        self.power_up()
        return False

    def _unplug(self, now: float, seconds: float) -> None:
        self._unplug_until = now + seconds
        self.port.unplug()
        self.stats["unplug"] += 1

    def _jump(self, ms: int) -> None:
        self.timer.jump(ms)
        self.stats["clock_jump"] += 1
