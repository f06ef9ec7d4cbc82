"""The shipped environments: they load, rasterise, and their plans fit their rooms."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from dflog.errors import ConfigError
from dflog.world.blueprint import FREE, OCCUPIED, Blueprint, load_blueprint, parse_blueprint
from dflog.world.environments import RECORDINGS, resolve_environment, shipped_environments

ENVIRONMENTS = ["env1", "env2", "env3", "env4", "env5", "env6"]
CLEARANCE = 0.4  # metres from any feature, for stations and drives


@pytest.fixture(scope="module", params=ENVIRONMENTS)
def blueprint(request: pytest.FixtureRequest) -> Blueprint:
    return load_blueprint(resolve_environment(request.param))


def test_the_six_environments_ship() -> None:
    assert shipped_environments() == ENVIRONMENTS


def test_resolve_names_and_paths(tmp_path: Path) -> None:
    assert resolve_environment("env3") == RECORDINGS / "env3" / "blueprint.toml"
    own = tmp_path / "lab.yaml"
    own.write_text("image: lab.pgm\n")
    assert resolve_environment(own) == own
    with pytest.raises(ConfigError, match=r"unknown environment 'env9': expected one of "
                                         r"env1, env2, env3, env4, env5, env6 or a \.toml/\.yaml"):
        resolve_environment("env9")
    with pytest.raises(ConfigError, match=r"gone\.toml: no such blueprint file"):
        resolve_environment(tmp_path / "gone.toml")


def test_environment_1_starts_at_the_papers_cell() -> None:
    bp = load_blueprint(resolve_environment("env1"))
    assert bp.frame.resolution == 0.05
    assert bp.start_cell == (72, 63)
    assert bp.rasterise().data[63, 72] == FREE
    assert bp.start_pose()[:2] == pytest.approx((-0.5 + 72.5 * 0.05, -0.5 + 63.5 * 0.05))
    assert [s.name for s in bp.samples] == ["P1", "P2", "P3", "P4"]
    assert [s.size for s in bp.samples] == [136, 140, 88, 110]  # Table 1's "Total cells"
    assert "glass" in {f.material for f in bp.features}


def test_sample_names_follow_the_paper() -> None:
    names = {env: [s.name for s in load_blueprint(resolve_environment(env)).samples]
             for env in ENVIRONMENTS}
    assert {"G1", "G2", "G4"} <= set(names["env2"])
    assert {"H1", "H2", "H3"} <= set(names["env3"])
    assert names["env4"]


def test_the_rooms_where_the_laser_fails_too() -> None:
    materials = {env: {f.material for f in load_blueprint(resolve_environment(env)).features}
                 for env in ("env5", "env6")}
    assert materials["env5"] == {"wall", "glass", "obstacle"}
    assert materials["env6"] == {"wall", "absorbent", "mirror", "glass", "obstacle"}


def test_rasterises_to_a_closed_room(blueprint: Blueprint) -> None:
    grid = blueprint.rasterise()
    assert grid.data.shape == (blueprint.frame.height, blueprint.frame.width)
    col, row = blueprint.start_cell
    assert grid.data[row, col] == FREE
    # The free floor is enclosed: it never reaches the grid's border.
    border = np.concatenate([grid.data[0], grid.data[-1], grid.data[:, 0], grid.data[:, -1]])
    assert not (border == FREE).any()
    assert (grid.data == FREE).sum() > 0.3 * grid.data.size


def test_samples_lie_on_their_truth(blueprint: Blueprint) -> None:
    grid = blueprint.rasterise()
    assert blueprint.samples
    for block in blueprint.samples:
        assert 64 <= block.size <= 152, block.name
        assert block.row + block.rows <= grid.data.shape[0], block.name
        assert block.col + block.cols <= grid.data.shape[1], block.name
        expected = OCCUPIED if block.truth == "occupied" else FREE
        assert (grid.data[block.cells] == expected).all(), block.name


def test_stations_stand_in_free_space_clear_of_features(blueprint: Blueprint) -> None:
    grid = blueprint.rasterise()
    assert 8 <= len(blueprint.stations) <= 15
    cols, rows = blueprint.frame.cell_of(blueprint.stations[:, 0], blueprint.stations[:, 1])
    assert (grid.data[rows, cols] == FREE).all()
    assert blueprint.clearance(blueprint.stations[:, :2]).min() >= CLEARANCE


def test_paths_keep_clear_of_features(blueprint: Blueprint) -> None:
    assert blueprint.paths
    for path in blueprint.paths:
        w = path.waypoints
        points = np.concatenate([np.linspace(a, b, 100) for a, b in itertools.pairwise(w)])
        assert blueprint.clearance(points).min() >= CLEARANCE, path.name
        assert np.allclose(w[0], blueprint.start_pose()[:2]), path.name


def test_round_trips_through_toml(blueprint: Blueprint) -> None:
    again = parse_blueprint(blueprint.to_toml())
    assert again == blueprint and again.features == blueprint.features
    assert again.rasterise() == blueprint.rasterise()


def test_the_first_station_is_the_start(blueprint: Blueprint) -> None:
    assert np.allclose(blueprint.stations[0], blueprint.start_pose())
