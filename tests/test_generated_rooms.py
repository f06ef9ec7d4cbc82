"""Generated rooms (``random:SEED``): deterministic, valid, reachable, varied, and simulated and
built from the name alone."""

from __future__ import annotations

import itertools
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from dflog.app import cli
from dflog.errors import ConfigError, DflogError
from dflog.recording.reader import open_recording
from dflog.world.blueprint import FREE, UNKNOWN, Blueprint, load_blueprint, parse_blueprint
from dflog.world.environments import environment_blueprint, resolve_environment
from dflog.world.generated import (
    OBSTACLE_GAP,
    ROUTE_CLEARANCE,
    SIDE_RANGE,
    STATION_CLEARANCE,
    STATION_COUNT,
    STATION_SPACING,
    THICKNESS_RANGE,
    generated_blueprint,
)
from dflog.world.rig import load_rig
from recorders.rigs import PAPER_ROBOT
from recorders.sim.motion import ROBOT_CLEARANCE, RoutePlanner
from recorders.sim.session import check_room, robot_radius
from recorders.sim.world import World

SEEDS = range(1, 41)
SECTIONS = {"glass", "mirror", "absorbent"}


@pytest.fixture(scope="module")
def rooms() -> dict[int, Blueprint]:
    return {seed: generated_blueprint(seed) for seed in SEEDS}


def extent(room: Blueprint) -> np.ndarray:
    """(width, depth) of the outline, whose south-west corner is (0, 0)."""
    return np.vstack([f.points for f in room.features if f.kind == "segment"]).max(axis=0)


def test_the_seed_decides_the_room() -> None:
    room = generated_blueprint(5)
    assert room.name == "random-5"
    assert room.to_toml() == generated_blueprint(5).to_toml()
    assert room.to_toml() != generated_blueprint(6).to_toml()
    assert generated_blueprint(np.int64(5)) == room


@pytest.mark.parametrize("seed", [-1, 2.0, True])
def test_a_seed_is_an_integer_of_zero_or_more(seed: object) -> None:
    with pytest.raises(DflogError, match="expected an integer >= 0"):
        generated_blueprint(seed)  # type: ignore[arg-type]


def test_random_seed_names_a_generated_room() -> None:
    assert environment_blueprint("random:7") == (generated_blueprint(7), "random:7")
    path = resolve_environment("env1")
    assert environment_blueprint("env1") == (load_blueprint(path), str(path))


@pytest.mark.parametrize("name", ["random:x", "random:-3", "random:", "random:7.5"])
def test_a_bad_random_name_says_what_was_expected(name: str) -> None:
    with pytest.raises(ConfigError, match=rf"'{re.escape(name)}': expected random:SEED with "
                                          r"SEED an integer >= 0"):
        environment_blueprint(name)


def test_an_unknown_name_lists_random_seed() -> None:
    with pytest.raises(ConfigError, match=r"unknown environment 'env9': expected one of env1, "
                                          r".*, random:SEED \(a generated room\) or a "
                                          r"\.toml/\.yaml blueprint path"):
        environment_blueprint("env9")


@pytest.mark.slow
def test_every_room_reads_back_from_its_own_toml(rooms: dict[int, Blueprint]) -> None:
    for seed, room in rooms.items():
        again = parse_blueprint(room.to_toml(), f"random-{seed}")
        assert again == room and again.to_toml() == room.to_toml()


@pytest.mark.slow
def test_every_room_passes_the_simulators_check(rooms: dict[int, Blueprint]) -> None:
    radius = robot_radius(load_rig(PAPER_ROBOT))
    for room in rooms.values():
        check_room(room, room.name, radius, stations=True)
        check_room(room, room.name, radius, stations=False)  # the tour's straight legs


@pytest.mark.slow
def test_stations_stand_clear_apart_and_start_the_room(rooms: dict[int, Blueprint]) -> None:
    for room in rooms.values():
        stations = room.stations
        assert STATION_COUNT[0] <= len(stations) <= STATION_COUNT[1]
        assert room.clearance(stations[:, :2]).min() >= STATION_CLEARANCE
        gaps = [math.dist(a[:2], b[:2]) for a, b in itertools.combinations(stations, 2)]
        assert min(gaps) >= STATION_SPACING - 1e-9
        np.testing.assert_allclose(room.start_pose(), stations[0], atol=1e-9)
        degrees = np.degrees(stations[:, 2])
        np.testing.assert_allclose(degrees, np.round(degrees), atol=1e-9)
        # Every station stands on the floor the walls close in: free, and the grid's rim is
        # beyond the walls (unknown), so no gap in the outline lets the floor out.
        grid = room.rasterise()
        cols, rows = room.frame.cell_of(stations[:, 0], stations[:, 1])
        assert (grid.data[rows, cols] == FREE).all()
        rim = np.concatenate([grid.data[0], grid.data[-1], grid.data[:, 0], grid.data[:, -1]])
        assert (rim == UNKNOWN).all()
    headings = np.concatenate([room.stations[:, 2] for room in rooms.values()])
    quadrants = np.floor((headings % (2 * math.pi)) / (math.pi / 2))
    assert set(quadrants.tolist()) == {0.0, 1.0, 2.0, 3.0}


@pytest.mark.slow
def test_the_route_planner_reaches_every_station(rooms: dict[int, Blueprint]) -> None:
    assert ROUTE_CLEARANCE == ROBOT_CLEARANCE  # what the generator checks reachability with
    for room in rooms.values():
        planner = RoutePlanner(World.from_blueprint(room))
        loop = np.vstack([room.stations[:, :2], room.stations[:1, :2]])
        for a, b in itertools.pairwise(loop):
            np.testing.assert_allclose(planner.route(a, b)[-1], b)


@pytest.mark.slow
def test_the_tour_visits_every_station_in_order(rooms: dict[int, Blueprint]) -> None:
    for room in rooms.values():
        (tour,) = room.paths
        waypoints = tour.waypoints
        np.testing.assert_allclose(waypoints[0], room.stations[0, :2])
        np.testing.assert_allclose(waypoints[-1], room.stations[0, :2])
        at = [int(np.flatnonzero(np.all(np.isclose(waypoints, s[:2]), axis=1))[0])
              for s in room.stations]
        assert at == sorted(at) and at[0] == 0


@pytest.mark.slow
def test_obstacles_keep_their_gap_from_walls_and_each_other(
        rooms: dict[int, Blueprint]) -> None:
    for room in rooms.values():
        obstacles = [f for f in room.features if f.material == "obstacle"]
        assert all(f.kind == "polygon" for f in obstacles)
        for obstacle in obstacles:
            rest = [f for f in room.features if f is not obstacle]
            others = Blueprint("rest", rest, room.frame, [], room.start_cell,
                               segment_thickness=room.segment_thickness)
            assert others.clearance(obstacle.points).min() >= OBSTACLE_GAP


@pytest.mark.slow
def test_walls_and_sections_are_segments_of_the_outline(rooms: dict[int, Blueprint]) -> None:
    for room in rooms.values():
        assert THICKNESS_RANGE[0] <= room.segment_thickness <= THICKNESS_RANGE[1]
        outline = [f for f in room.features if f.material != "obstacle"]
        assert all(f.kind == "segment" for f in outline)
        assert {f.material for f in outline} <= {"wall"} | SECTIONS
        # A window, mirror or panel is one straight piece, end to end with the wall polylines.
        for section in (f for f in outline if f.material in SECTIONS):
            assert len(section.points) == 2
            ends = np.vstack([f.points[[0, -1]] for f in outline if f is not section])
            for end in section.points:
                assert np.isclose(ends, end).all(axis=1).any()
        assert room.frame.resolution == 0.05
        assert (room.frame.origin_x, room.frame.origin_y) == (-0.5, -0.5)
        width, depth = extent(room)
        assert (room.frame.width, room.frame.height) == (round((width + 1) / 0.05),
                                                         round((depth + 1) / 0.05))


@pytest.mark.slow
def test_the_rooms_vary_and_say_what_they_have(rooms: dict[int, Blueprint]) -> None:
    materials = [{f.material for f in room.features} for room in rooms.values()]
    for material in ("glass", "mirror", "absorbent", "obstacle"):
        assert sum(material in m for m in materials) >= 4, material
    sides = np.vstack([extent(room) for room in rooms.values()])
    assert SIDE_RANGE[0] <= sides.min() < 5.0 and 9.0 < sides.max() <= SIDE_RANGE[1]
    shapes = [room.description.split(" room")[0].split(" m ")[1] for room in rooms.values()]
    assert {"rectangular", "L-shaped"} == set(shapes)
    counts = [sum(f.material == "obstacle" for f in room.features) for room in rooms.values()]
    assert min(counts) == 0 and max(counts) >= 5
    for room in rooms.values():
        has = {f.material for f in room.features}
        assert room.description.startswith(f"{extent(room)[0]:g} x {extent(room)[1]:g} m ")
        assert ("glass window" in room.description) == ("glass" in has)
        assert ("mirror" in room.description) == ("mirror" in has)
        assert ("absorbent panel" in room.description) == ("absorbent" in has)
        assert ("no obstacles" in room.description) == ("obstacle" not in has)
        assert len([f for f in room.features if f.kind == "polygon"]) == (
            sum(int(w) if w.isdigit() else 1 for w in re.findall(
                r"\b(a|\d) (?:tables?|box(?:es)?|pillars?)\b", room.description)))


@pytest.mark.slow
def test_simulate_random_seed_and_build(tmp_path: Path) -> None:
    from analysis.jobs import open_scored

    recording, maps = tmp_path / "room3.mcap", tmp_path / "maps"
    assert cli.main(["simulate", "random:3", "--stations", "--seed", "2",
                     "--out", str(recording)]) == 0
    rec = open_recording(recording)
    room = generated_blueprint(3)
    assert rec.blueprint == room
    assert rec.session["environment"] == "random-3" and rec.session["seed"] == "2"
    events = rec.events()
    assert (events["msg"].str.starts_with("begin ")).sum() == len(room.stations)
    # Scoring finds the room from the attachment: no file of that name exists.
    _, scored, name = open_scored(str(recording))
    assert scored == room and name == "random-3"

    assert cli.main(["build", str(recording), "--out", str(maps)]) == 0
    fused = np.load(maps / "fused.prob.npy")
    assert fused.shape == (room.frame.height, room.frame.width)
    summary = json.loads((maps / "summary.json").read_text())
    assert summary["grids"]["fused"]["match"] > 0.3


def test_a_bad_room_seed_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x.mcap"
    assert cli.main(["simulate", "random:x", "--out", str(out)]) == ConfigError.exit_code
    assert capsys.readouterr().err == (
        "dflog simulate: error: environment 'random:x': expected random:SEED with SEED an "
        "integer >= 0 (a generated room), e.g. random:7\n")
    assert not out.exists()


def test_an_emulated_rig_may_see_a_generated_room() -> None:
    from dflog.world.rig import parse_rig
    from recorders.emulators.runner import emulation_blueprint

    text = (Path(__file__).resolve().parents[1] / "recorders" / "rigs" / "emulated.toml"
            ).read_text()
    assert 'environment = "env1"' in text
    rig = parse_rig(text.replace('environment = "env1"', 'environment = "random:7"'))
    assert emulation_blueprint(rig).to_toml() == generated_blueprint(7).to_toml()
    bad = parse_rig(text.replace('environment = "env1"', 'environment = "random:x"'))
    with pytest.raises(ConfigError, match="expected random:SEED"):
        emulation_blueprint(bad)
