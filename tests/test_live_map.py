"""The live map: LGMs on growing tiles equal LGMs on a fixed frame, and a session mapped message
by message as it is written equals the offline build of the finished recording."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from analysis.lgm import LogOddsGrid
from analysis.live.mapper import LiveMapper
from analysis.live.tiles import TILE_CELLS, TiledLogOddsGrid
from analysis.rebuild import BuildConfig, iter_build
from analysis.sensor_model import ConeModel, LaserModel, Scan
from dflog.errors import DflogError
from dflog.recording import cdr
from dflog.recording.follow import FollowedRecording
from dflog.recording.writer import RecordingWriter
from dflog.world.blueprint import GridFrame, parse_blueprint
from dflog.world.rig import parse_rig

RES = 0.05
SONAR = ConeModel(beta=math.radians(15), max_range=3.0, tolerance=0.05)
LASER = LaserModel(math.radians(0.18), 4.0, 0.05)


def test_a_tiled_grid_equals_the_fixed_grid_cell_by_cell() -> None:
    frame = GridFrame(-6.0, -5.0, RES, 280, 220)
    fixed, tiled = LogOddsGrid(frame), TiledLogOddsGrid(0.0, 0.0, RES)
    rng = np.random.default_rng(11)
    angles = np.linspace(-2.0, 2.0, 200)
    for _ in range(25):
        x, y, yaw = rng.uniform(-2, 2), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi)
        reading = rng.uniform(0.3, 2.5)
        for grid in (fixed, tiled):
            grid.add_reading(SONAR, x, y, yaw, reading)
        ranges = rng.uniform(0.5, 3.5, angles.size)
        ranges[::17] = np.inf
        for grid in (fixed, tiled):
            grid.add_reading(LASER, x, y, yaw, Scan(angles, ranges))
    logodds, updates = tiled.dense(frame)
    assert np.array_equal(updates, fixed.updates)
    assert np.abs(logodds - fixed.logodds).max() <= 1e-9
    assert updates.sum() > 0
    # the tiles cover the touched cells and no more than their tiles
    bounds = tiled.bounds()
    assert bounds is not None and bounds.width % TILE_CELLS == 0
    touched = np.argwhere(fixed.updates > 0)
    rows = {(int(r) + round(frame.origin_y / RES)) // TILE_CELLS for r, _ in touched}
    cols = {(int(c) + round(frame.origin_x / RES)) // TILE_CELLS for _, c in touched}
    assert {row for row, _ in tiled.tiles} == rows
    assert {col for _, col in tiled.tiles} == cols
    assert tiled.nbytes == len(tiled.tiles) * TILE_CELLS**2 * (8 + 4)
    assert all(counts.any() for _, counts in tiled.tiles.values())


def _messages(path: str) -> tuple[list, FollowedRecording]:
    followed = FollowedRecording(path)
    messages = []
    while not (followed.finished or followed.stopped):
        messages += followed.poll()
    followed.close()
    return messages, followed


def live_map(path: str, config: BuildConfig, per_step: int) -> LiveMapper:
    """The recording's messages through a live map, ``per_step`` at a time."""
    messages, followed = _messages(path)
    assert followed.finished and followed.rig_toml
    mapper = LiveMapper(config, parse_rig(followed.rig_toml),
                        parse_blueprint(followed.blueprint_toml) if followed.blueprint_toml
                        else None)
    for start in range(0, len(messages), per_step):
        mapper.add(messages[start:start + per_step])
        mapper.advance()
    mapper.finish()
    return mapper


def assert_live_equals_offline(path: str, config: BuildConfig, mapper: LiveMapper,
                               sonar: bool = True) -> None:
    build = iter_build(path, BuildConfig(**{**vars(config), "snapshot": "end"}))
    for _ in build:
        pass
    offline = build.grids()
    live = mapper.grids(frame=build.frame)
    assert set(live) == set(offline)
    for name, grid in offline.items():
        assert np.array_equal(live[name].known, grid.known), name
        assert np.abs(live[name].prob - grid.prob).max() <= 1e-9, name
    assert mapper.counts.sonar == build.report.counts["sonar"]
    assert mapper.counts.laser_scans == build.report.counts["laser_scans"]
    assert mapper.counts.laser_beams == build.report.counts["laser_beams"]
    assert build.report.counts["laser_scans"]["mapped"] > 0
    assert (build.report.counts["sonar"]["echo"] > 0) == sonar


def test_a_simulated_drive_mapped_live_equals_its_build() -> None:
    config = BuildConfig()
    mapper = live_map("recordings/env1/env1.mcap", config, per_step=250)
    assert_live_equals_offline("recordings/env1/env1.mcap", config, mapper)
    assert mapper.waiting == 0


def without_blueprint(source: str, out: Path) -> str:
    """``source`` written again without its blueprint (so a build plans its own extent)."""
    messages, followed = _messages(source)
    with RecordingWriter(out, rig_text=followed.rig_toml) as writer:
        for m in messages:
            writer.write(m.topic, cdr.decode(m.schema_name, m.data), m.log_time_ns,
                         m.publish_time_ns)
    return str(out)


def test_a_live_map_on_the_lattice_of_a_planned_extent_with_a_clamp(tmp_path: Path) -> None:
    # no blueprint frame to borrow: the build plans the extent, its origin on the resolution
    path = without_blueprint("recordings/env3/env3.mcap", tmp_path / "env3.mcap")
    config = BuildConfig(clamp=(0.12, 0.97), resolution=0.1)
    mapper = live_map(path, config, per_step=97)
    assert mapper.blueprint is None
    assert_live_equals_offline(path, config, mapper)


def test_readings_wait_for_the_poses_that_place_them() -> None:
    messages, followed = _messages("recordings/env1/env1.mcap")
    mapper = LiveMapper(BuildConfig(), parse_rig(followed.rig_toml))
    scans = [m for m in messages if m.topic == "/scan"][:5]
    mapper.add(scans)
    assert mapper.advance() == 0 and mapper.waiting == 5  # no pose yet
    poses = [m for m in messages if m.topic == "/pose"]
    mapper.add(poses)
    assert mapper.advance() == 5 and mapper.waiting == 0


def test_a_live_map_refuses_an_offline_only_option() -> None:
    with pytest.raises(DflogError, match="readings_per_pose 3"):
        LiveMapper(BuildConfig(readings_per_pose=3))


def test_a_real_log_mapped_live_equals_its_build(tmp_path: Path) -> None:
    # a real laser log (CARMEN, corrected poses, no blueprint): the live map agrees there too
    from recorders.importers.carmen import import_carmen

    path = tmp_path / "orebro.mcap"
    import_carmen(Path(__file__).resolve().parents[1] / "recordings" / "carmen"
                  / "orebro-corrected.log.gz", path)
    config = BuildConfig()
    mapper = live_map(str(path), config, per_step=64)
    assert mapper.blueprint is None and not mapper.has_sonar  # a laser log
    assert_live_equals_offline(str(path), config, mapper, sonar=False)
