"""The SCIP 2.0 laser driver against the emulated UBG-04LX-F01 over real pseudo-terminals."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import serial
from support.devices import wait_until
from support.wire import VirtualTime, Wire

from dflog.errors import ConfigError, DeviceError
from dflog.world.rig import LaserSpec, Mount
from recorders.drivers.clock import DeviceClock, Unwrapper, median_offset_ns
from recorders.drivers.scip2 import Scip2Laser
from recorders.drivers.sink import CollectingSink
from recorders.emulators.device import FaultPlan
from recorders.emulators.pty import PtyPort
from recorders.emulators.scip2 import Scip2Emulator

SPEC = LaserSpec(name="hokuyo", topic="/scan", frame_id="laser", mount=Mount(0.1, 0.0, 0.0),
                 min_range=0.02, max_range=5.6, first_step=44, last_step=725, front_step=384,
                 steps_per_turn=1024, scan_period=0.028)
STEPS = SPEC.last_step - SPEC.first_step + 1


def ramp(world_time: float) -> np.ndarray:
    """1000 mm everywhere, with error codes 0 and 7 at two steps."""
    values = np.full(STEPS, 1000, np.int64)
    values[10], values[20] = 0, 7
    return values


@contextlib.contextmanager
def laser(tmp_path, spec: LaserSpec = SPEC, **options) -> Iterator[tuple]:
    """An emulator on a pty and a connected, streaming driver."""
    port = PtyPort(tmp_path / "laser")
    emulator = Scip2Emulator(port, spec, options.pop("measure", ramp), **options)
    emulator.start()
    sink = CollectingSink()
    driver = Scip2Laser(spec, sink, str(port.path))
    stop = threading.Event()
    thread = None
    try:
        driver.connect()
        thread = threading.Thread(target=driver.run, args=(stop,), daemon=True)
        thread.start()
        yield emulator, driver, sink
    finally:
        stop.set()
        if thread is not None:
            thread.join(timeout=5)
        driver.close()
        emulator.stop()


def scans(sink: CollectingSink) -> list:
    return sink.on("/scan")


def drained(emulator: Scip2Emulator, sink: CollectingSink) -> int:
    """Pause the device, wait until every scan it sent is in, return how many it sent intact."""
    emulator.pause()
    time.sleep(0.1)
    wait_until(lambda: len(scans(sink)) >= emulator.stats["scan"])
    return emulator.stats["scan"]


@pytest.mark.parametrize("start_mode", ["scip1.1", "time_adjust", "streaming", "scip2"])
def test_bring_up_from_every_start_mode(tmp_path, start_mode):
    with laser(tmp_path, start_mode=start_mode) as (_emulator, driver, sink):
        assert driver.identity.pp["AFRT"] == "384"
        assert driver.identity.vv["PROT"] == "SCIP 2.0"
        assert driver.identity.ii["STAT"] == "Sensor works well."
        wait_until(lambda: len(scans(sink)) >= 5)
        texts = [text for _, kind, text, _ in sink.events if kind == "bring-up"]
        if start_mode == "scip1.1":
            assert any("SCIP2.0" in text for text in texts)
        elif start_mode == "time_adjust":
            assert any("TM2" in text for text in texts)
        else:
            assert texts == []


def test_scans_carry_pp_geometry_and_never_an_error_code_as_distance(tmp_path):
    with laser(tmp_path) as (_emulator, _driver, sink):
        wait_until(lambda: len(scans(sink)) >= 3)
    scan = scans(sink)[0]
    assert scan.ranges.shape == (STEPS,)
    assert scan.angle_min == pytest.approx((44 - 384) * 2 * np.pi / 1024)
    assert scan.angle_increment == pytest.approx(2 * np.pi / 1024)
    assert scan.scan_time == pytest.approx(60 / 2143)  # PP SCAN in rpm
    assert scan.time_increment == pytest.approx(60 / 2143 / 1024)
    assert (scan.range_min, scan.range_max) == (pytest.approx(0.02), pytest.approx(5.6))
    assert np.isposinf(scan.ranges[10]) and np.isnan(scan.ranges[20])
    assert scan.ranges[0] == pytest.approx(1.0)


@pytest.mark.parametrize(("fault", "kinds"), [("flip", {"checksum", "resync"}),
                                               ("garbage", {"resync"}),
                                               ("cut", {"resync"})])
def test_damaged_stream_costs_only_the_damaged_scan(tmp_path, fault, kinds):
    with laser(tmp_path, seed=3) as (emulator, _driver, sink):
        wait_until(lambda: len(scans(sink)) >= 3)
        for injected in range(1, 4):
            emulator.inject(fault)
            wait_until(lambda: emulator.stats[fault] == injected)  # noqa: B023
            count = len(scans(sink))
            wait_until(lambda: len(scans(sink)) >= count + 2)  # noqa: B023
        emitted = drained(emulator, sink)
        assert len(scans(sink)) == emitted  # every intact scan is in, damaged ones are not
        seen = [kind for kind in sink.kinds() if kind in kinds]
        assert len(seen) >= 3


def test_periodic_faults_each_leave_an_event(tmp_path):
    faults = FaultPlan(flip_every=7, garbage_every=11, cut_every=13)
    with laser(tmp_path, faults=faults, seed=5) as (emulator, _driver, sink):
        wait_until(lambda: emulator.stats["cut"] >= 2)
        emulator.faults = FaultPlan()  # a cut shows only when the next frame comes: let it come
        count = len(scans(sink))
        wait_until(lambda: len(scans(sink)) >= count + 3)
        emitted = drained(emulator, sink)
        injected = sum(emulator.stats[kind] for kind in ("flip", "garbage", "cut"))
        events = [k for k in sink.kinds() if k in {"checksum", "resync"}]
        assert len(scans(sink)) == emitted
        assert len(events) >= injected


def test_reconnects_after_the_port_closes_and_reopens(tmp_path):
    with laser(tmp_path) as (emulator, _driver, sink):
        wait_until(lambda: len(scans(sink)) >= 3)
        emulator.unplug_for(0.4)
        wait_until(lambda: "reconnect" in sink.kinds())
        before = len(scans(sink))
        wait_until(lambda: len(scans(sink)) >= before + 5)
    kinds = sink.kinds()
    assert kinds.index("disconnect") < kinds.index("reconnect")
    assert emulator.stats["unplug"] == 1


def virtual_laser(monkeypatch, **options) -> tuple[VirtualTime, Wire, Scip2Emulator,
                                                    Scip2Laser, CollectingSink]:
    """The real driver connected to the real emulator over a :class:`Wire` on virtual time."""
    import recorders.drivers.scip2 as driver_module
    import recorders.emulators.device as device_module
    import recorders.emulators.scip2 as emulator_module

    clock = VirtualTime()
    clock.install(monkeypatch, times=(device_module, emulator_module),
                  host_times=(emulator_module, driver_module))
    wire = Wire(clock, threading.Event())
    monkeypatch.setattr(driver_module, "open_port", lambda *_: wire.open())
    emulator = Scip2Emulator(wire, SPEC, ramp, **options)  # type: ignore[arg-type]
    emulator.power_up()
    wire.device = emulator
    sink = CollectingSink()
    driver = Scip2Laser(SPEC, sink, "wire")
    driver.connect()  # ... TM0, TM1 x 10 (2 of them held up), TM2, BM, MD
    return clock, wire, emulator, driver, sink


def stream_scans(wire: Wire, driver: Scip2Laser, sink: CollectingSink, count: int,
                 after_each: Callable[[int], None] = lambda _: None) -> None:
    """Run the driver until it has published ``count`` scans; ``after_each(n)`` after the n-th."""
    def publish(topic, message, at, publish=sink.publish) -> None:
        publish(topic, message, at)
        after_each(len(scans(sink)))
        if len(scans(sink)) >= count:
            wire.stop.set()

    sink.publish = publish  # type: ignore[method-assign]
    driver.run(wire.stop)
    assert wire.closed and len(scans(sink)) == count


FIRST_STEP_NS = SPEC.first_step * (60 / 2143 / 1024) * 1e9  # 2143 rpm, 1024 steps a turn


def latch_errors(emulator: Scip2Emulator, sink: CollectingSink) -> np.ndarray:
    """Each stamp less the first step's time (the device latches at step 0) less the host time
    the device latched it (ns)."""
    latched = np.array([host for _, host in emulator.latched])
    return np.array([scan.stamp_ns - FIRST_STEP_NS for scan in scans(sink)]) - latched


def test_clock_mapping_puts_each_scan_at_its_latch_time(monkeypatch):
    drift_ppm = 80
    clock, wire, emulator, driver, sink = virtual_laser(monkeypatch, clock_start_ms=123_456,
                                                        clock_drift_ppm=drift_ppm)
    synchronised = clock.now
    stream_scans(wire, driver, sink, 60)
    assert sink.events == []
    # each stamp is its device time through the mapping, plus the time the laser takes from
    # step 0 (where the device latches its timestamp) to the first step
    assert all(abs(scan.stamp_ns - driver.clock.to_host(device_ms * 1_000_000) - FIRST_STEP_NS)
               < 1 for (device_ms, _), scan in zip(emulator.latched, scans(sink), strict=True))
    # The device counts whole milliseconds, so the TM1 offset and each scan's count are each
    # within 1 ms of the truth, the same way: the stamps are under 1 ms off the latch, plus the
    # drift since the exchange. (The mean of the exchanges instead of their median is 3.5 ms.)
    since_sync_s = clock.now - synchronised
    assert np.abs(latch_errors(emulator, sink)).max() < 1e6 + drift_ppm * 1e-6 * since_sync_s * 1e9


def test_timestamp_wrap_keeps_stamps_continuous(monkeypatch):
    start = (1 << 24) - 300  # the 24-bit millisecond timer wraps 0.3 s after power-up
    _clock, wire, emulator, driver, sink = virtual_laser(monkeypatch, clock_start_ms=start)
    stream_scans(wire, driver, sink, 40)
    counts = np.array([device_ms for device_ms, _ in emulator.latched])
    assert (np.diff(counts) < 0).sum() == 1  # the counter wrapped once, mid-run
    # no 4.66 h leap at the wrap: every stamp stays within the 1 ms tick of its latch time
    assert np.abs(latch_errors(emulator, sink)).max() < 1e6
    assert sink.events == []


def test_clock_jump_is_an_event_and_stamps_stay_continuous(monkeypatch):
    _clock, wire, emulator, driver, sink = virtual_laser(monkeypatch)

    def jump_after_ten(count: int) -> None:
        if count == 10:
            emulator.jump_clock(5000)

    stream_scans(wire, driver, sink, 30, jump_after_ten)
    assert emulator.stats["clock_jump"] == 1
    counts = np.array([device_ms for device_ms, _ in emulator.latched])
    assert np.flatnonzero(np.diff(counts) > 1000).tolist() == [9]  # from the 11th scan on
    # The 11th scan re-anchors the mapping on arrival times: the jump it reports is 5 s less
    # at most the 1 ms tick (its count and the lowest before it are each truncated) ...
    [(source, kind, text, _)] = sink.events
    jump_ms = float(text.split("by ")[1].split(" ms")[0])
    assert (source, kind) == ("hokuyo", "clock") and 4999 < jump_ms <= 5000
    # ... and the stamps stay on the latch times, before and after: the TM1 offset's tick and
    # the scan's own tick before, plus the re-anchoring sample's tick after (never the 5 s)
    errors = latch_errors(emulator, sink)
    assert np.abs(errors[:10]).max() < 1e6 and np.abs(errors[10:]).max() < 2e6


def test_missing_port_is_named(tmp_path):
    driver = Scip2Laser(SPEC, CollectingSink(), str(tmp_path / "ttyACM9"))
    with pytest.raises(DeviceError, match="ttyACM9 does not exist"):
        driver.connect()


def test_busy_port_is_named(tmp_path):
    port = PtyPort(tmp_path / "laser")
    holder = serial.Serial(str(port.path), exclusive=True)
    try:
        with pytest.raises(DeviceError, match="busy"):
            Scip2Laser(SPEC, CollectingSink(), str(port.path)).connect()
    finally:
        holder.close()
        port.close()


def test_a_device_that_answers_something_else_is_refused(tmp_path):
    port = PtyPort(tmp_path / "sonar")
    stop = threading.Event()

    def chatter() -> None:  # a MaxSonar: R### lines whatever it is told
        while not stop.is_set():
            port.read(0.02)
            port.send(b"R045\r")

    thread = threading.Thread(target=chatter, daemon=True)
    thread.start()
    try:
        driver = Scip2Laser(SPEC, CollectingSink(), str(port.path), reply_timeout=0.2)
        with pytest.raises(DeviceError, match=r"no SCIP 2\.0 device answered QT "
                           r"\(no answer; expected a Hokuyo URG\)$"):
            driver.connect()
    finally:
        stop.set()
        thread.join()
        port.close()


def test_rig_disagreeing_with_pp_is_refused_by_key(tmp_path):
    port = PtyPort(tmp_path / "laser")
    emulator = Scip2Emulator(port, SPEC, ramp)
    emulator.start()
    wrong = LaserSpec(**{**SPEC.__dict__, "front_step": 380})
    try:
        with pytest.raises(ConfigError, match=r"laser.front_step = 380 .* AFRT = 384"):
            Scip2Laser(wrong, CollectingSink(), str(port.path)).connect()
    finally:
        emulator.stop()


def test_single_gd_scan(tmp_path):
    port = PtyPort(tmp_path / "laser2")
    emulator = Scip2Emulator(port, SPEC, ramp)
    emulator.start()
    driver = Scip2Laser(SPEC, CollectingSink(), str(port.path))
    try:
        driver.connect()
        scan = driver.grab_scan()
    finally:
        driver.close()
        emulator.stop()
    assert scan is not None and scan.ranges[0] == pytest.approx(1.0)


# --- the clock mapping on synthetic arrivals ---------------------------------------------------

def test_median_offset_and_unwrapping_by_hand():
    # midpoints 5, 15, 6 against device time 100: offsets -95, -85, -94, median -94
    assert median_offset_ns([(0, 100, 10), (0, 100, 30), (0, 100, 12)]) == -94
    unwrap = Unwrapper(24).unwrap
    assert [unwrap(v) for v in (16_777_000, 16_777_215, 10, 500)] == \
        [16_777_000, 16_777_215, 16_777_226, 16_777_716]


def synthetic_scans(drift_ppm: float, seconds: float = 120.0, jump_at: int | None = None,
                    jump_ns: int = 0):
    """(true host ns, device ns, arrival ns) of scans every 28 ms; arrivals 20 ms late plus
    exponential jitter (mean 2 ms)."""
    rng = np.random.default_rng(7)
    host = np.arange(0, int(seconds * 1e9), 28_000_000, dtype=np.int64) + 10**18
    device = ((host - host[0]) * (1 + drift_ppm * 1e-6)).astype(np.int64) + 5_000_000_000
    if jump_at is not None:
        device[jump_at:] += jump_ns
    arrival = host + 20_000_000 + rng.exponential(2e6, len(host)).astype(np.int64)
    return host, device, arrival


def test_drift_is_tracked_on_arrival_times():
    host, device, arrival = synthetic_scans(drift_ppm=200.0)
    offset = int(host[0] - device[0]) + 300_000  # TM1 gave the offset to 0.3 ms
    clock = DeviceClock(offset)
    errors = []
    for h, d, a in zip(host, device, arrival, strict=True):
        assert clock.observe(int(d), int(a)) is None
        errors.append(clock.to_host(int(d)) - h)
    # untracked, 200 ppm over 120 s would be 24 ms off by the end
    assert np.abs(errors).max() < 1.5e6


@pytest.mark.parametrize("jump_ns", [3_000_000_000, -3_000_000_000])
def test_clock_jumps_are_reported_and_re_anchored(jump_ns):
    host, device, arrival = synthetic_scans(drift_ppm=50.0, seconds=30.0, jump_at=500,
                                            jump_ns=jump_ns)
    clock = DeviceClock(int(host[0] - device[0]))
    jumps, errors = [], []
    for h, d, a in zip(host, device, arrival, strict=True):
        if (jump := clock.observe(int(d), int(a))) is not None:
            jumps.append(jump)
        errors.append(clock.to_host(int(d)) - h)
    assert jumps == [pytest.approx(jump_ns, abs=10e6)]
    settled = np.abs(errors[520 if jump_ns > 0 else 560:])  # a step back is confirmed in 1 s
    assert settled.max() < 2e6  # then the mapping is as good as before


@pytest.mark.parametrize("catch_up_ns", [10_000, 14_000_000])
def test_a_stalled_host_is_no_clock_jump(catch_up_ns):
    host, device, arrival = synthetic_scans(drift_ppm=0.0, seconds=10.0)
    # 2 s without reading, then the backlog is worked off in a burst or at twice the scan rate
    stalled = slice(100, 100 + round(2.0 / 0.028))
    count = stalled.stop - stalled.start
    arrival[stalled] = arrival[stalled.stop] + np.arange(count) * catch_up_ns
    arrival[stalled.stop:] = np.maximum(arrival[stalled.stop:], arrival[stalled][-1])
    clock = DeviceClock(int(host[0] - device[0]))
    assert all(clock.observe(int(d), int(a)) is None for d, a in zip(device, arrival,
                                                                     strict=True))
    assert abs(clock.to_host(int(device[-1])) - host[-1]) < 1e6


def test_known_latency_anchors_a_clock_without_exchange():
    host, device, arrival = synthetic_scans(drift_ppm=-100.0, seconds=60.0)
    clock = DeviceClock(latency_ns=20_000_000)
    errors = []
    for h, d, a in zip(host, device, arrival, strict=True):
        clock.observe(int(d), int(a))
        errors.append(clock.to_host(int(d)) - h)
    assert np.abs(errors[100:]).max() < 1.5e6
