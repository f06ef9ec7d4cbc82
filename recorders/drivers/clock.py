"""Clocks: the one host clock of a session, and device clocks mapped onto it.

A device stamps its measurements with its own counter (the Hokuyo's 24-bit millisecond timer,
the sonar multiplexer's and the odometry board's millisecond clocks). :class:`DeviceClock` maps
that counter onto the host clock: a fixed offset (measured with a request/reply exchange such as
SCIP's TM1, or fixed by a documented latency), corrected for drift by tracking the lower envelope
of the arrival times, and re-anchored when the device clock jumps.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

_WALL_AT_START = time.time_ns()
_MONOTONIC_AT_START = time.monotonic_ns()


def host_time_ns() -> int:
    """Host time in ns since the Unix epoch, advancing with the monotonic clock.

    Anchored once on the wall clock so that every thread of a session shares one clock that never
    steps backwards when NTP adjusts the wall clock (log times per channel never go backwards).
    """
    return _WALL_AT_START + time.monotonic_ns() - _MONOTONIC_AT_START


class Unwrapper:
    """Unwraps a counter of ``bits`` bits that restarts at 0 (e.g. the 24-bit laser timer)."""

    def __init__(self, bits: int) -> None:
        self.modulus = 1 << bits
        self._last: int | None = None
        self._base = 0

    def unwrap(self, value: int) -> int:
        if self._last is not None and value < self._last - self.modulus // 2:
            self._base += self.modulus
        self._last = value
        return self._base + value


def median_offset_ns(samples: list[tuple[int, int, int]]) -> int:
    """Host-minus-device offset from (host before, device time, host after) exchanges.

    Each exchange gives ``(before + after) / 2 - device`` (the device read its clock halfway
    through the round trip, as urg_node and hokuyo_node assume); the median rejects the exchanges
    that a scheduling hiccup made asymmetric. ``host = device + offset``.
    """
    if not samples:
        raise ValueError("no clock samples")
    offsets = [(before + after) // 2 - device for before, device, after in samples]
    return int(np.median(offsets))


class DeviceClock:
    """Maps a device clock (ns) onto the host clock, tracking drift on arrival times.

    ``r = arrival - device`` is the offset plus a latency that is never below a floor. The floor
    is estimated per bucket of device time (the minimum of ``r`` in the bucket) and a line through
    the last bucket minima gives the drift. ``host(device) = device + floor(device) - latency``,
    where ``latency`` is either given (a documented transmission delay) or calibrated once, when
    the first bucket closes, so that the mapping continues a measured offset (``offset_ns``,
    e.g. from TM1) without a step.

    A sample far below the floor (the device clock stepped forward), or samples far above it,
    all equally late, for ``confirm_ns`` of arrival time in a row (it stepped back), is a jump:
    the envelope restarts from the new samples and the latency is kept, so host times continue.
    A host that stalled is no clock step: it delivers its backlog in a burst, ever less late,
    so the late samples neither span the confirmation time nor agree on their lateness.
    """

    def __init__(self, offset_ns: int | None = None, *, latency_ns: int | None = None,
                 bucket_ns: int = 2_000_000_000, buckets: int = 30,
                 jump_ns: int = 500_000_000, confirm_ns: int = 1_000_000_000) -> None:
        if (offset_ns is None) == (latency_ns is None):
            raise ValueError("give either a measured offset or a known latency")
        self._offset = offset_ns
        self._latency = latency_ns
        self._bucket_ns = bucket_ns
        self._closed: deque[tuple[int, int]] = deque(maxlen=buckets)
        self._bucket_start: int | None = None
        self._bucket_min: tuple[int, int] | None = None  # (device, r) of the open bucket
        self._jump_ns = jump_ns
        self._confirm_ns = confirm_ns
        self._above: list[tuple[int, int, int]] = []  # (device, r, arrival) far above
        self._line: tuple[float, float, int] | None = None  # slope, intercept, reference device

    # the envelope

    def _fit(self) -> None:
        devices = np.array([d for d, _ in self._closed], dtype=np.float64)
        floors = np.array([r for _, r in self._closed], dtype=np.float64)
        reference = int(devices[-1])
        if len(self._closed) == 1:
            self._line = (0.0, floors[0], reference)
            return
        slope, intercept = np.polyfit(devices - reference, floors, 1)
        slope = float(np.clip(slope, -1e-3, 1e-3))  # beyond 1000 ppm is noise, not a crystal
        intercept = float(np.mean(floors - slope * (devices - reference)))
        self._line = (slope, intercept, reference)

    def _envelope(self, device_ns: int) -> float | None:
        if self._line is not None:
            slope, intercept, reference = self._line
            return intercept + slope * (device_ns - reference)
        if self._bucket_min is not None:
            return float(self._bucket_min[1])
        return None

    def to_host(self, device_ns: int) -> int:
        """The host time (ns) of a device time."""
        if self._latency is None:
            assert self._offset is not None
            return device_ns + self._offset
        envelope = self._envelope(device_ns)
        if envelope is None:
            raise ValueError("no arrival observed yet: the mapping has no anchor")
        return device_ns + round(envelope) - self._latency

    # observations

    def observe(self, device_ns: int, arrival_ns: int) -> int | None:
        """Take one arrival; returns the size of a detected clock jump (ns), else None."""
        r = arrival_ns - device_ns
        envelope = self._envelope(device_ns)
        if envelope is not None:
            residual = r - envelope
            if residual < -self._jump_ns:
                return self._restart([(device_ns, r)], envelope)
            if residual > self._jump_ns:
                above = self._above
                above.append((device_ns, r, arrival_ns))
                while max(s[1] for s in above) - min(s[1] for s in above) > self._jump_ns // 4:
                    above.pop(0)  # lateness still changing: a backlog, not a step
                if arrival_ns - above[0][2] >= self._confirm_ns:
                    return self._restart([(d, late) for d, late, _ in above], envelope)
                return None
        self._above.clear()
        self._add(device_ns, r)
        return None

    def _add(self, device_ns: int, r: int) -> None:
        if self._bucket_start is None:
            self._bucket_start = device_ns
        elif device_ns - self._bucket_start >= self._bucket_ns:
            assert self._bucket_min is not None
            self._close_bucket()
            self._bucket_start = device_ns
        if self._bucket_min is None or r < self._bucket_min[1]:
            self._bucket_min = (device_ns, r)

    def _close_bucket(self) -> None:
        assert self._bucket_min is not None
        if self._latency is None:
            assert self._offset is not None
            self._latency = self._bucket_min[1] - self._offset
        self._closed.append(self._bucket_min)
        self._bucket_min = None
        self._fit()

    def _restart(self, samples: list[tuple[int, int]], envelope: float) -> int:
        if self._latency is None:
            assert self._offset is not None
            self._latency = round(envelope) - self._offset
        device_ns, r = min(samples, key=lambda sample: sample[1])
        jump = round(envelope - r)  # > 0: the device clock stepped forward
        self._closed.clear()
        self._line = None
        self._bucket_start = device_ns
        self._bucket_min = (device_ns, r)
        self._above = []
        return jump
