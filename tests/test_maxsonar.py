"""The MaxSonar ring drivers (direct and multiplexed) against emulators over pseudo-terminals."""

from __future__ import annotations

import contextlib
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from support.devices import wait_until
from support.wire import VirtualTime, Wire

from dflog.errors import ConfigError, DeviceError
from dflog.world.rig import parse_rig
from recorders.drivers.maxsonar import (
    RANGING_S,
    SERIAL_S,
    DirectRing,
    MuxRing,
    open_ring,
    parse_reading,
    sonar_wiring,
)
from recorders.drivers.sink import CollectingSink
from recorders.emulators.maxsonar import DirectSonarEmulator, MuxSonarEmulator
from recorders.emulators.pty import PtyPort
from recorders.emulators.scip2 import Scip2Emulator
from recorders.protocols.lineproto import (
    LineChecksumError,
    LineFormatError,
    LineFramer,
    decode_sentence,
    encode_sentence,
)

NAMES = ("s1", "s2", "s3")


def ring_toml(kind: str, ports: list[str], channels: list[int] | None = None,
              spacing: float = 0.049) -> str:
    text = '[rig]\nname = "ring"\nbase_frame = "base_link"\n'
    for index, name in enumerate(NAMES):
        text += (f'[[sonar]]\nname = "{name}"\nframe = "sonar_{name}"\nx = 0.0\ny = 0.0\n'
                 f'yaw_deg = {30 * index}\nbeta_deg = 15.0\nmin_range = 0.1524\n'
                 f'max_range = 6.4516\n[sonar.transport]\nkind = "{kind}"\n'
                 f'port = "{ports[index]}"\n')
        if channels is not None:
            text += f"channel = {channels[index]}\n"
    order = ", ".join(f'"{name}"' for name in ("s2", "s1", "s3"))
    text += f'[sonar_firing]\norder = [{order}]\nspacing_s = {spacing}\n'
    return text + '[odometry]\nsource = "fixed"\n'


def inches_of(name: str) -> int:
    return 40 + 10 * NAMES.index(name)


@contextlib.contextmanager
def running(driver):
    stop = threading.Event()
    driver.connect()
    thread = threading.Thread(target=driver.run, args=(stop,), daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=5)


def readings(sink: CollectingSink) -> list[tuple[str, float, int]]:
    return [(topic.rsplit("/", 1)[1], message.range, message.stamp_ns)
            for topic, message, _ in sink.messages]


# --- framing ---------------------------------------------------------------------------------

def test_ez1_reading_frames():
    assert parse_reading(b"R045") == (45, 0)
    assert parse_reading(b"#%R254") == (254, 2)  # garbage before a frame costs nothing
    assert parse_reading(b"R0R123") == (123, 2)  # a cut frame runs into the next one
    for bad in (b"R04", b"R300", b"R005", b"045", b"RABC"):
        with pytest.raises(LineFormatError):
            parse_reading(bad)


def test_sentences_round_trip_and_catch_a_flipped_bit():
    line = encode_sentence("R", 3, 45, 1200)
    assert line.startswith(b"$R,3,45,1200*") and line.endswith(b"\r\n")
    assert decode_sentence(line.rstrip(b"\r\n")) == ["R", "3", "45", "1200"]
    damaged = bytearray(line.rstrip(b"\r\n"))
    damaged[5] ^= 0x04
    with pytest.raises(LineChecksumError):
        decode_sentence(bytes(damaged))


def test_xor_checksum_by_hand():
    # R , 1 , 6 , 0: 52 ^ 2C = 7E, ^ 31 = 4F, ^ 2C = 63, ^ 36 = 55, ^ 2C = 79, ^ 30 = 49
    assert encode_sentence("R", 1, 6, 0) == b"$R,1,6,0*49\r\n"


def test_line_framer_drops_the_first_partial_frame():
    framer = LineFramer()
    framer.feed(b"12,1000*4B\r\n$R,1,6,0*49\r\n$R,1")
    assert framer.next_line() == b"$R,1,6,0*49"
    assert framer.next_line() is None
    assert framer.discarded == 12


# --- wiring ----------------------------------------------------------------------------------

def test_wiring_of_a_mux_ring():
    rig = parse_rig(ring_toml("mux", ["/dev/m"] * 3, [4, 2, 7]))
    wiring = sonar_wiring(rig, {"/dev/m": "/dev/pts/9"})
    assert wiring.kind == "mux" and wiring.channels == {4: "s1", 2: "s2", 7: "s3"}
    assert set(wiring.ports.values()) == {"/dev/pts/9"}
    assert isinstance(open_ring(rig, CollectingSink()), MuxRing)


@pytest.mark.parametrize(("kind", "ports", "channels", "message"), [
    ("mux", ["/dev/m", "/dev/n", "/dev/m"], [1, 2, 3], r"sonar\[1\].transport.port"),
    ("mux", ["/dev/m"] * 3, [1, 1, 3], r"sonar\[1\].transport.channel: 1 is already"),
    ("maxsonar", ["/dev/a", "/dev/b", "/dev/a"], None, r"sonar\[2\].transport.port"),
    ("laser", ["/dev/a", "/dev/b", "/dev/c"], None, r"kind"),
])
def test_wiring_mistakes_name_the_key(kind, ports, channels, message):
    text = ring_toml(kind, ports, channels)
    if kind == "laser":  # parse_rig refuses unknown kinds itself
        with pytest.raises(ConfigError, match=message):
            parse_rig(text)
        return
    with pytest.raises(ConfigError, match=message):
        sonar_wiring(parse_rig(text))


def test_mixed_wiring_is_refused():
    rig = parse_rig(ring_toml("mux", ["/dev/m"] * 3, [1, 2, 3]))
    direct = replace(rig.sonars[2], transport={"kind": "maxsonar", "port": "/dev/x"})
    rig = replace(rig, sonars=(*rig.sonars[:2], direct))
    with pytest.raises(ConfigError, match=r"sonar\[2\].transport.kind.*one sequence"):
        sonar_wiring(rig)


# --- direct ring -----------------------------------------------------------------------------

# how long the driver waits for a sensor's first reading over the ptys (0.3 s by default, for
# the 54 ms an EZ1 takes): a loaded host can hold an emulator up for a second or two
PATIENT_S = 2.0


@contextlib.contextmanager
def direct_ring(tmp_path, **options):
    ports = {name: PtyPort(tmp_path / name) for name in NAMES}
    emulators = {name: DirectSonarEmulator(port, name, lambda t, n=name: inches_of(n),
                                           **options)
                 for name, port in ports.items()}
    for emulator in emulators.values():
        emulator.start()
    rig = parse_rig(ring_toml("maxsonar", [str(ports[n].path) for n in NAMES]))
    sink = CollectingSink()
    driver = open_ring(rig, sink)
    assert isinstance(driver, DirectRing)
    driver.reply_timeout = PATIENT_S
    try:
        yield emulators, driver, sink
    finally:
        driver.close()
        for emulator in emulators.values():
            emulator.stop()


def test_direct_ring_fires_in_order_and_stamps_the_trigger(monkeypatch):
    import recorders.drivers.maxsonar as driver_module
    import recorders.emulators.device as device_module

    # the driver against three sensors on virtual time: when each trigger went out is known
    clock = VirtualTime()
    clock.install(monkeypatch, times=(device_module, driver_module), host_times=(driver_module,))
    wires = {name: Wire(clock, threading.Event(), held_every=0) for name in NAMES}
    triggered: dict[str, list[int]] = {name: [] for name in NAMES}
    for name, wire in wires.items():
        wire.device = DirectSonarEmulator(wire, name,  # type: ignore[arg-type]
                                          lambda t, n=name: inches_of(n))
        wire.device.power_up()

        def receive(data, now, device=wire.device, noted=triggered[name]) -> None:
            noted.append(clock.host_ns())  # when the byte got to the sensor
            DirectSonarEmulator.receive(device, data, now)

        wire.device.receive = receive  # type: ignore[method-assign]
    monkeypatch.setattr(driver_module, "open_port", lambda port, *_: wires[port].open())
    monkeypatch.setattr(driver_module, "select", clock.select_module(list(wires.values())))
    rig = parse_rig(ring_toml("maxsonar", list(NAMES)))
    sink = CollectingSink()
    driver = open_ring(rig, sink)
    assert isinstance(driver, DirectRing)
    driver.connect()  # one trigger each, to check every sensor answers
    stop = threading.Event()

    def publish(topic, message, at, publish=sink.publish) -> None:
        publish(topic, message, at)
        if len(sink.messages) >= 30:
            stop.set()

    sink.publish = publish  # type: ignore[method-assign]
    driver.run(stop)
    assert sink.events == []
    got = readings(sink)
    assert {name: rng for name, rng, _ in got} == {n: inches_of(n) * 0.0254 for n in NAMES}
    # the rig's firing order (after the stop, readings in flight still come in)
    assert [name for name, _, _ in got] == (["s2", "s1", "s3"] * 11)[:len(got)]
    assert len(got) >= 30
    # every reading is stamped when its sensor's trigger went out: within the write of the
    # byte, which gets there OUT_S after the write begins and returns BACK_S after that; the
    # stamps are the rig's 49 ms apart
    sent = np.array([triggered[name][1 + index // 3] for index, (name, _, _) in enumerate(got)])
    stamps = np.array([stamp for _, _, stamp in got])
    assert (stamps - sent >= -Wire.OUT_S * 1e9 - 1).all()
    assert (stamps - sent <= Wire.BACK_S * 1e9 + 1).all()
    assert np.abs(np.diff(stamps) - rig.firing.spacing * 1e9).max() <= 1
    # and it came one EZ1 cycle and its 9600-baud reading after the trigger
    arrivals = np.array([at for _, _, at in sink.messages])
    assert np.abs(arrivals - sent - round((RANGING_S + SERIAL_S) * 1e9)).max() <= 1
    for _topic, message, _ in sink.messages:
        assert message.field_of_view == pytest.approx(2 * np.radians(15.0))


def test_direct_ring_survives_damage_and_an_unplugged_sensor(tmp_path):
    with direct_ring(tmp_path, seed=2) as (emulators, driver, sink), running(driver):
        wait_until(lambda: len(sink.messages) >= 6)
        emulators["s1"].inject("garbage")
        emulators["s3"].inject("flip")
        wait_until(lambda: emulators["s3"].stats["flip"] == 1)
        emulators["s2"].unplug_for(0.3)
        wait_until(lambda: "reconnect" in sink.kinds())
        count = len([r for r in readings(sink) if r[0] == "s2"])
        wait_until(lambda: len([r for r in readings(sink) if r[0] == "s2"]) > count + 2)
    kinds = sink.kinds()
    assert "resync" in kinds  # garbage skipped, and the flipped frame dropped
    assert kinds.index("disconnect") < kinds.index("reconnect")
    assert all(name in {"s1", "s2", "s3"} for name, *_ in sink.events)


def test_direct_sensor_that_never_answers_is_named(monkeypatch):
    import recorders.drivers.maxsonar as driver_module
    import recorders.emulators.device as device_module

    # on virtual time: s1 and s2 answer their trigger, s3 takes it and never answers, and the
    # driver's reply timeout passes on the same clock however slow the host is
    clock = VirtualTime()
    clock.install(monkeypatch, times=(device_module, driver_module), host_times=(driver_module,))
    wires = {name: Wire(clock, threading.Event(), held_every=0) for name in NAMES}
    for name, wire in wires.items():
        wire.device = DirectSonarEmulator(wire, name, lambda t: 50)  # type: ignore[arg-type]
        wire.device.power_up()
    wires["s3"].device.receive = lambda data, now: None  # type: ignore[method-assign]
    monkeypatch.setattr(driver_module, "open_port", lambda port, *_: wires[port].open())
    monkeypatch.setattr(driver_module, "select", clock.select_module(list(wires.values())))
    driver = open_ring(parse_rig(ring_toml("maxsonar", list(NAMES))), CollectingSink())
    with pytest.raises(DeviceError, match=r"sonar s3 on s3: no R###"):
        driver.connect()


# --- multiplexer -----------------------------------------------------------------------------

CHANNELS = {"s1": 4, "s2": 2, "s3": 7}


@contextlib.contextmanager
def mux_ring(tmp_path, **options):
    port = PtyPort(tmp_path / "mux")
    measures = {CHANNELS[n]: (lambda t, n=n: inches_of(n)) for n in NAMES}
    emulator = MuxSonarEmulator(port, measures, **options)
    emulator.start()
    rig = parse_rig(ring_toml("mux", [str(port.path)] * 3, [CHANNELS[n] for n in NAMES]))
    sink = CollectingSink()
    driver = open_ring(rig, sink)
    try:
        yield emulator, driver, sink
    finally:
        driver.close()
        emulator.stop()


def test_mux_configures_the_firing_and_maps_the_board_clock(monkeypatch):
    import recorders.drivers.board as board_module
    import recorders.emulators.device as device_module
    import recorders.emulators.maxsonar as emulator_module

    # the driver against the board on virtual time, every 4th line it reads held up 31 ms
    clock = VirtualTime()
    clock.install(monkeypatch, times=(device_module, emulator_module),
                  host_times=(emulator_module, board_module))
    wire = Wire(clock, threading.Event(), late_every=4)
    monkeypatch.setattr(board_module, "open_port", lambda *_: wire.open())
    measures = {CHANNELS[n]: (lambda t, n=n: inches_of(n)) for n in NAMES}
    emulator = MuxSonarEmulator(wire, measures,  # type: ignore[arg-type]
                                clock_start_ms=(1 << 32) - 300)
    emulator.power_up()
    wire.device = emulator
    rig = parse_rig(ring_toml("mux", ["wire"] * 3, [CHANNELS[n] for n in NAMES]))
    sink = CollectingSink()
    driver = open_ring(rig, sink)
    driver.connect()
    assert driver.identity["sonar.mux.inputs"] == "3"

    def publish(topic, message, at, publish=sink.publish) -> None:
        publish(topic, message, at)
        if len(sink.messages) >= 60:  # 2.9 s of readings
            wire.stop.set()

    sink.publish = publish  # type: ignore[method-assign]
    driver.run(wire.stop)
    assert len(sink.messages) == 60 and sink.events == []
    got = readings(sink)
    assert {name: rng for name, rng, _ in got} == {n: inches_of(n) * 0.0254 for n in NAMES}
    fired = list(emulator.fired)[:60]  # one more may be on its way
    assert [CHANNELS[name] for name, _, _ in got] == [channel for channel, _ in fired] == \
        [2, 4, 7] * 20  # the rig's firing order s2, s1, s3
    assert emulator.timer.ms() > 1 << 32  # the uint32 board clock wrapped 0.3 s in
    # Each stamp is its board time plus the lowest lateness seen minus the documented latency:
    # the trigger time plus the difference of the wire's delay (the EZ1's cycle and reading,
    # then the wire) and the documented one, less the board's 1 ms tick, late lines or not
    # (give or take the 256 ns a float64 resolves of an envelope near 1.7e18 ns).
    offset = round((RANGING_S + SERIAL_S + Wire.OUT_S) * 1e9) - driver.latency_ns()
    errors = np.array([stamp - host - offset for (_, _, stamp), (_, host) in zip(got, fired,
                                                                                 strict=True)])
    tick, ulp = 1_000_000, 256
    assert (errors > -tick - ulp).all() and (errors <= ulp).all()


@pytest.mark.parametrize(("fault", "kind"), [("flip", "checksum"), ("garbage", "resync"),
                                             ("cut", "resync")])
def test_mux_damage_costs_only_the_damaged_line(tmp_path, fault, kind):
    with mux_ring(tmp_path, seed=4) as (emulator, driver, sink), running(driver):
        wait_until(lambda: len(sink.messages) >= 3)
        emulator.inject(fault)
        wait_until(lambda: emulator.stats[fault] == 1)
        count = len(sink.messages)
        wait_until(lambda: len(sink.messages) >= count + 3)
        emulator.pause()
        time.sleep(0.1)
        wait_until(lambda: len(sink.messages) >= emulator.stats["reading"])
        emitted = emulator.stats["reading"]
    assert kind in sink.kinds()
    assert len(sink.messages) == emitted  # nothing lost but the damaged line


def test_mux_reconnects_after_an_unplug(tmp_path):
    with mux_ring(tmp_path) as (emulator, driver, sink), running(driver):
        wait_until(lambda: len(sink.messages) >= 3)
        emulator.unplug_for(0.3)
        wait_until(lambda: "reconnect" in sink.kinds())
        count = len(sink.messages)
        wait_until(lambda: len(sink.messages) >= count + 3)
    kinds = sink.kinds()
    assert kinds.index("disconnect") < kinds.index("reconnect")


def test_mux_port_with_a_laser_behind_it_is_refused(tmp_path):
    from dflog.world.rig import LaserSpec, Mount

    spec = LaserSpec("hokuyo", "/scan", "laser", Mount(0, 0, 0), 0.02, 5.6, 44, 725, 384,
                     1024, 0.028)
    port = PtyPort(tmp_path / "mux")
    laser = Scip2Emulator(port, spec, lambda t: np.full(682, 1000))
    laser.start()
    rig = parse_rig(ring_toml("mux", [str(port.path)] * 3, [1, 2, 3]))
    driver = open_ring(rig, CollectingSink())
    driver.reply_timeout = 0.3
    try:
        # a SCIP device echoes "$I*49" back: that is no SONARMUX identity
        with pytest.raises(DeviceError, match=r"sonar multiplexer on \S+mux: .*expected"):
            driver.connect()
    finally:
        laser.stop()
