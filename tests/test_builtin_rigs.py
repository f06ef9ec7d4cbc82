"""The built-in rigs: ARIA's published sonar geometry, read by name wherever a rig file is."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from dflog.app.cli import main
from dflog.errors import ConfigError
from dflog.world.rig import load_rig, parse_rig
from dflog.world.robots import builtin_names, builtin_rig_text


def test_every_built_in_rig_parses_and_cites_its_source() -> None:
    assert builtin_names() == ("pioneer-2dx", "pioneer-3dx", "pioneer-3at", "peoplebot")
    for name in builtin_names():
        text = builtin_rig_text(name)
        rig = parse_rig(text, name)
        assert rig.name == name and rig.laser is None and rig.odometry.source == "imported"
        assert "reedhedges/AriaCoda, params/" in text
        assert [s.name for s in rig.sonars] == [f"s{i}" for i in range(1, len(rig.sonars) + 1)]
        assert {(s.beta, s.min_range, s.max_range) for s in rig.sonars} == {
            (math.radians(15.0), 0.1, 5.0)}


def test_the_pioneer_3dx_ring_is_arias() -> None:
    rig = load_rig("pioneer-3dx")
    assert len(rig.sonars) == 16
    # ARIA p3dx.p: SonarUnit 0 69 136 90, SonarUnit 3 166 27 10, SonarUnit 11 -255 -27 -170
    for index, (x, y, heading) in ((0, (0.069, 0.136, 90.0)), (3, (0.166, 0.027, 10.0)),
                                   (11, (-0.255, -0.027, -170.0))):
        mount = rig.sonars[index].mount
        assert (mount.x, mount.y, math.degrees(mount.yaw)) == pytest.approx((x, y, heading))
    # the front array (s1-s8) sits ahead of the centre and faces forward or sideways, the rear
    # array (s9-s16) sits behind it and faces back or sideways
    front, rear = rig.sonars[:8], rig.sonars[8:]
    assert all(s.mount.x > 0 and math.cos(s.mount.yaw) >= -1e-12 for s in front)
    assert all(s.mount.x < 0 and math.cos(s.mount.yaw) <= 1e-12 for s in rear)
    # s4 and s5 look 10 degrees either side of straight ahead, mirror images of each other
    s4, s5 = rig.sonars[3].mount, rig.sonars[4].mount
    assert (s4.x, s4.y, s4.yaw) == pytest.approx((s5.x, -s5.y, -s5.yaw))


def test_the_other_robots_rings() -> None:
    at = load_rig("pioneer-3at")
    assert len(at.sonars) == 16
    assert (at.sonars[0].mount.x, at.sonars[8].mount.x) == (0.147, -0.144)  # p3at.p units 0, 8
    # ARIA's p2dx.p holds the same units as its p3dx.p
    assert load_rig("pioneer-2dx").sonars == load_rig("pioneer-3dx").sonars
    peoplebot = load_rig("peoplebot")
    assert len(peoplebot.sonars) == 32
    assert peoplebot.sonars[:16] == load_rig("pioneer-3dx").sonars
    assert (peoplebot.sonars[27].mount.x, peoplebot.sonars[27].mount.y) == (-0.29, -0.027)


def test_a_file_wins_over_a_name_and_an_unknown_name_is_refused(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ConfigError, match=r"rig 'pioneer-9': no such file, and no built-in rig "
                                          r"of that name \(built-in: pioneer-2dx, pioneer-3dx, "
                                          r"pioneer-3at, peoplebot"):
        load_rig("pioneer-9")
    monkeypatch.chdir(tmp_path)
    own = builtin_rig_text("pioneer-3dx").replace('name = "pioneer-3dx"', 'name = "mine"')
    (tmp_path / "pioneer-3dx").write_text(own)
    assert load_rig("pioneer-3dx").name == "mine"
    with pytest.raises(ConfigError, match=r"pioneer-3dx\.toml: cannot read rig file"):
        load_rig("pioneer-3dx.toml")  # a file name is never taken for a rig's name


def test_dflog_rigs_lists_them(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["rigs"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["name", "robot", "sonars", "source"]
    assert lines[2].split()[:4] == ["pioneer-3dx", "Pioneer", "3-DX", "16"]
    assert lines[2].endswith("ARIA params/p3dx.p (reedhedges/AriaCoda)")
    assert main(["rigs", "--toml", "peoplebot"]) == 0
    assert parse_rig(capsys.readouterr().out).name == "peoplebot"
    assert main(["rigs", "--toml", "nope"]) == 3
    assert capsys.readouterr().err.startswith("dflog rigs: error: rig 'nope': no such file")
