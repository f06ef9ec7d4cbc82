"""Rig files: the paper robot, defaults, round trips and every kind of bad input."""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from dflog.errors import ConfigError, DflogError
from dflog.world.rig import (
    LaserSpec,
    Mount,
    OdometrySpec,
    Rig,
    SonarFiring,
    SonarSpec,
    firing_spacing,
    load_rig,
    parse_rig,
)

PAPER_ROBOT = Path(__file__).resolve().parents[1] / "recorders" / "rigs" / "paper-robot.toml"


def small_rig() -> dict[str, Any]:
    """A valid two-sonar rig with a laser, as a TOML document."""
    sonar = {"name": "a", "frame": "sonar_a", "x": 0.1, "y": 0.0, "yaw_deg": 0.0,
             "beta_deg": 15.0, "min_range": 0.15, "max_range": 6.0}
    return {
        "rig": {"name": "small", "base_frame": "base_link"},
        "sonar": [sonar, {**sonar, "name": "b", "frame": "sonar_b", "yaw_deg": 90}],
        "sonar_firing": {"order": ["b", "a"], "spacing_s": 0.05},
        "laser": {"name": "lidar", "frame": "laser", "x": 0, "y": 0, "yaw_deg": 0,
                  "min_range": 0.02, "max_range": 5.6, "first_step": 44, "last_step": 725,
                  "front_step": 384, "steps_per_turn": 1024, "scan_period_s": 0.028},
        "odometry": {"source": "fixed"},
    }


def parse(document: dict[str, Any]) -> Any:
    return parse_rig(tomli_w.dumps(document), source="small.toml")


def test_paper_robot_is_the_papers_rig() -> None:
    rig = load_rig(PAPER_ROBOT)
    assert [s.name for s in rig.sonars] == [f"s{k}" for k in range(1, 8)]
    assert rig.firing.order == tuple(f"s{k}" for k in range(1, 8))
    assert rig.firing.spacing == 0.049
    # Anticlockwise firing: each sonar looks 30 deg further left than the one before.
    yaws = [math.degrees(s.mount.yaw) for s in rig.sonars]
    assert yaws == pytest.approx([-90, -60, -30, 0, 30, 60, 90])
    first = rig.sonars[0]
    assert (first.mount.x, first.mount.y) == (0.0, -0.2)
    assert first.topic == "/sonar/s1" and first.frame_id == "sonar_s1"
    assert first.min_range == pytest.approx(6 * 0.0254)
    assert first.max_range == pytest.approx(254 * 0.0254)
    assert first.beta == pytest.approx(math.radians(15.0))
    assert first.field_of_view == pytest.approx(math.radians(30.0))
    laser = rig.laser
    assert laser is not None and laser.topic == "/scan"
    assert (laser.min_range, laser.max_range, laser.scan_period) == (0.02, 5.6, 0.028)
    assert laser.beam_count == 682
    # (44 - 384) * 360 / 1024 and (725 - 384) * 360 / 1024 degrees: the 240 deg field of view.
    assert math.degrees(laser.step_angle(44)) == pytest.approx(-119.53125)
    assert math.degrees(laser.step_angle(725)) == pytest.approx(119.8828125)
    assert rig.odometry.source == "simulated" and rig.odometry.topic == "/pose"


def test_round_trip_through_toml() -> None:
    rig = load_rig(PAPER_ROBOT)
    text = rig.to_toml()
    again = parse_rig(text)
    assert again == rig
    assert again.to_toml() == text


def test_defaults_for_optional_keys() -> None:
    rig = parse(small_rig())
    assert [s.topic for s in rig.sonars] == ["/sonar/a", "/sonar/b"]
    assert rig.laser is not None and rig.laser.topic == "/scan"
    assert rig.odometry.topic == "/pose"
    assert rig.odometry.wheel_base is None and rig.odometry.ticks_per_metre is None
    assert rig.sonars[0].transport == {} and rig.emulation == {}
    assert parse_rig(rig.to_toml()) == rig


def test_integer_numbers_are_accepted_as_floats() -> None:
    rig = parse(small_rig())
    assert rig.sonars[1].mount.yaw == pytest.approx(math.pi / 2)
    assert isinstance(rig.laser.mount.x, float)  # type: ignore[union-attr]


def test_sensor_by_frame() -> None:
    rig = parse(small_rig())
    sonar = rig.sensor_by_frame("sonar_b")
    assert isinstance(sonar, SonarSpec) and sonar.name == "b"
    assert isinstance(rig.sensor_by_frame("laser"), LaserSpec)
    with pytest.raises(ConfigError, match=r"no sensor has frame 'camera'.*sonar_a, sonar_b, laser"):
        rig.sensor_by_frame("camera")
    assert rig.sonar("a").frame_id == "sonar_a"


def test_laser_only_rig_and_emulation_pass_through() -> None:
    document = small_rig()
    del document["sonar"], document["sonar_firing"]
    document["emulation"] = {"laser": {"noise_mm": 5, "errors": [0, 19]}, "seed": 3}
    rig = parse(document)
    assert rig.sonars == () and rig.firing.order == ()
    assert rig.emulation == {"laser": {"noise_mm": 5, "errors": [0, 19]}, "seed": 3}
    assert parse_rig(rig.to_toml()) == rig


def test_odometry_geometry_required_for_wheel_odometry() -> None:
    document = small_rig()
    document["odometry"] = {"source": "odometry", "wheel_base": 0.3, "ticks_per_metre": 1000,
                            "transport": {"port": "/dev/ttyUSB0", "baudrate": 57600}}
    rig = parse(document)
    assert (rig.odometry.wheel_base, rig.odometry.ticks_per_metre) == (0.3, 1000.0)
    assert rig.odometry.transport == {"port": "/dev/ttyUSB0", "baudrate": 57600}
    del document["odometry"]["ticks_per_metre"]
    with pytest.raises(ConfigError, match=r"odometry\.ticks_per_metre: missing key"):
        parse(document)


@settings(max_examples=60, deadline=None)
@given(st.decimals(min_value=-180, max_value=180, places=6, allow_nan=False))
def test_yaw_degrees_survive_the_round_trip(yaw: Any) -> None:
    document = small_rig()
    document["sonar"][0]["yaw_deg"] = float(yaw)
    rig = parse(document)
    assert parse_rig(rig.to_toml()).sonars[0].mount.yaw == rig.sonars[0].mount.yaw
    assert f"yaw_deg = {float(yaw)!r}" in rig.to_toml()


def mutate(path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    """small_rig() with the key at ``path`` set to ``value`` (deleted when value is ...)."""
    document = copy.deepcopy(small_rig())
    target = document
    for key in path[:-1]:
        target = target[key]
    if value is ...:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return document


@pytest.mark.parametrize(("path", "value", "message"), [
    (("sonar", 1, "beta_deg"), ..., r"sonar\[1\]\.beta_deg: missing key"),
    (("sonar", 0, "colour"), "red", r"sonar\[0\]\.colour: unknown key"),
    (("sonar", 0, "x"), "left", r"sonar\[0\]\.x: expected a finite number, got 'left'"),
    (("sonar", 0, "x"), True, r"sonar\[0\]\.x: expected a finite number"),
    (("sonar", 1, "beta_deg"), 90.0, r"sonar\[1\]\.beta_deg: .*\(0, 90\)"),
    (("sonar", 1, "beta_deg"), 0, r"sonar\[1\]\.beta_deg: .*\(0, 90\)"),
    (("sonar", 0, "min_range"), 6.0, r"sonar\[0\]\.min_range: 6\.0 must be below max_range"),
    (("sonar", 0, "max_range"), -1.0, r"sonar\[0\]\.max_range: expected a number > 0"),
    (("sonar", 0, "name"), "", r"sonar\[0\]\.name: expected a non-empty string"),
    (("sonar", 1, "name"), "a", r"sonar\[1\]\.name: 'a' is already used by sonar\[0\]"),
    (("sonar", 1, "frame"), "laser", None),
    (("sonar", 0, "frame"), "base_link", r"sonar\[0\]\.frame: 'base_link' .*rig\.base_frame"),
    (("sonar", 0, "transport"), {"kind": "i2c"}, r"sonar\[0\]\.transport\.kind: .*'mux'"),
    (("sonar", 0, "transport"), {"baudrate": 0}, r"sonar\[0\]\.transport\.baudrate"),
    (("sonar", 0, "transport"), "serial", r"sonar\[0\]\.transport: expected a table"),
    (("sonar_firing", "order"), ["a", "c"], r"sonar_firing\.order\[1\]: unknown sonar 'c'"),
    (("sonar_firing", "order"), ["a"], r"sonar_firing\.order: does not fire sonar\(s\) b"),
    (("sonar_firing", "order"), ["a", "a"], r"sonar_firing\.order\[1\]: .*named twice"),
    (("sonar_firing", "spacing_s"), -0.1, r"sonar_firing\.spacing_s: expected a number >= 0"),
    (("sonar_firing", "order"), ..., r"sonar_firing\.order: missing key"),
    (("laser", "first_step"), 800, r"laser\.first_step: 800 must not exceed last_step 725"),
    (("laser", "last_step"), 44.5, r"laser\.last_step: expected an integer"),
    (("laser", "steps_per_turn"), 600, r"laser\.steps_per_turn: 600 must exceed"),
    (("laser", "scan_period_s"), ..., r"laser\.scan_period_s: missing key"),
    (("odometry", "source"), "gps", r"odometry\.source: expected one of 'odometry'"),
    (("odometry",), ..., r"odometry: missing key"),
    (("rig", "base_frame"), 3, r"rig\.base_frame: expected a non-empty string, got 3"),
    (("camera",), {"name": "c"}, r"camera: unknown key"),
])
def test_bad_rig_names_file_and_key(path: tuple[Any, ...], value: Any,
                                    message: str | None) -> None:
    with pytest.raises(ConfigError) as raised:
        parse(mutate(path, value))
    text = str(raised.value)
    assert text.startswith("small.toml: ")
    if message is None:  # a sonar reusing the laser's frame: reported at the laser
        assert "laser.frame: 'laser' is already used by sonar[1]" in text
    else:
        assert raised.match(message)


def test_firing_without_sonars_is_rejected() -> None:
    document = small_rig()
    del document["sonar"]
    with pytest.raises(ConfigError, match=r"sonar_firing: given but the rig has no \[\[sonar\]\]"):
        parse(document)


def test_toml_syntax_error_gives_the_line() -> None:
    text = tomli_w.dumps(small_rig()).replace('name = "small"', 'name = "small')
    with pytest.raises(ConfigError, match=r"broken\.toml: TOML syntax error: .*line 2"):
        parse_rig(text, source="broken.toml")


def test_unreadable_rig_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"missing\.toml: cannot read rig file"):
        load_rig(tmp_path / "missing.toml")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"[rig]\nname = \"\xff\"\n")
    with pytest.raises(ConfigError, match=r"binary\.toml: rig file is not UTF-8 text \(byte 14\)"):
        load_rig(binary)


def test_firing_may_leave_out_the_spacing_or_the_whole_table() -> None:
    # A log with one time a round knows the order (or not) but no spacing.
    document = small_rig()
    del document["sonar_firing"]["spacing_s"]
    rig = parse(document)
    assert (rig.firing.order, rig.firing.spacing) == (("b", "a"), 0.0)
    assert "spacing_s" not in rig.to_toml() and parse_rig(rig.to_toml()) == rig
    del document["sonar_firing"]
    assert parse(document).firing == SonarFiring(("a", "b"), 0.0)  # file order
    with pytest.raises(DflogError, match=r"rig 'small': \[sonar_firing\] spacing_s is not "
                                         r"given \(0\): the simulator needs"):
        firing_spacing(parse(document), "the simulator")
    assert firing_spacing(parse(small_rig()), "the simulator") == 0.05


def test_a_rig_written_from_python_reads_back() -> None:
    sonar = SonarSpec("left", "/sonar/left", "sonar_left", Mount(0.1, 0.12, math.radians(45)),
                      0.15, 6.45, beta=math.radians(12.5),
                      transport={"kind": "mux", "port": "/dev/ttyACM1"})
    rig = Rig("from-python", "base_link", (sonar,), None, OdometrySpec("imported", "/pose"),
              SonarFiring(("left",), 0.0), {"seed": 3})
    assert parse_rig(rig.to_toml()) == rig
    # Any radians: the file keeps degrees to 1e-9, which reads back within 2e-11 rad and
    # stays the same from then on.
    odd = Rig("odd", "base_link", (SonarSpec("s", "/sonar/s", "f", Mount(0.0, 0.0, 0.1), 0.0,
                                             5.0, beta=0.2),), None, rig.odometry,
              SonarFiring(("s",), 0.04))
    again = parse_rig(odd.to_toml())
    assert again.sonars[0].mount.yaw == pytest.approx(0.1, abs=2e-11)
    assert again.sonars[0].beta == pytest.approx(0.2, abs=2e-11)
    assert parse_rig(again.to_toml()) == again


@pytest.mark.parametrize(("value", "problem"), [("nan", "expected a finite number, got nan"),
                                                ("inf", "expected a finite number, got inf"),
                                                ("-5.0", "expected a number > 0, got -5.0")])
def test_a_transport_rate_is_checked_when_the_rig_is_read(value: str, problem: str) -> None:
    text = (Path(__file__).resolve().parents[1] / "recorders" / "rigs" / "emulated.toml"
            ).read_text(encoding="utf-8")
    assert text.count("rate_hz = 50\n") == 1  # the odometry's
    with pytest.raises(ConfigError, match=re.escape(f"odometry.transport.rate_hz: {problem}")):
        parse_rig(text.replace("rate_hz = 50\n", f"rate_hz = {value}\n"), "bad.toml")
