"""The sonar map of a continuous drive keeps the floor the robot swept free (docs/real-data.md):
in each shipped room (60 s drive, seed 1), fewer than 1% of the blueprint-free cells within the
robot's radius of the true path (its rig's sonar ring, 0.2 m) are occupied in the default sonar
LGM; within 0.5 m of the path, which also holds the free cells in front of the walls the robot
passed, the default leaves fewer cells occupied than Murphy's literal Region II
(``sonar_region_two = "murphy"``); and the default still finds the walls (F1 of the occupied
cells against the blueprint well above that of an empty map, 0)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from analysis.align import blueprint_on
from analysis.metrics import occupancy_confusion, path_corridor_share
from analysis.rebuild import BuildConfig, build_maps
from dflog.recording.reader import open_recording
from recorders.sim.session import robot_radius, simulate

DEFAULT = BuildConfig(snapshot="end")
MURPHY = replace(DEFAULT, sonar_region_two="murphy")
CORRIDOR_M = 0.5


@pytest.mark.slow
@pytest.mark.parametrize("env", ["env1", "env2", "env3", "env4"])
def test_default_sonar_map_keeps_the_swept_floor_free(env: str, tmp_path: Path) -> None:
    path = tmp_path / f"{env}.mcap"
    simulate(env, path, seed=1, duration=60.0)
    rec = open_recording(path)
    track = rec.poses("/pose/truth")
    xs, ys = track["x"].to_numpy(), track["y"].to_numpy()
    swept_m = robot_radius(rec.rig)
    shares, f1 = {}, {}
    for name, config in (("default", DEFAULT), ("murphy", MURPHY)):
        result = build_maps(rec, config)
        frame = result.report.frame
        truth = blueprint_on(rec.blueprint, frame)
        sonar = result.grids["sonar"].prob
        shares[name] = {radius: path_corridor_share(sonar, truth, frame, xs, ys, radius)
                        for radius in (swept_m, CORRIDOR_M)}
        f1[name] = occupancy_confusion(sonar, truth)["f1"]
    swept = shares["default"][swept_m]
    assert swept < 0.01, f"{env}: {swept:.2%} of the swept floor occupied"
    default, murphy = shares["default"][CORRIDOR_M], shares["murphy"][CORRIDOR_M]
    assert default < murphy, (f"{env}: {default:.2%} of the 0.5 m corridor occupied by the "
                              f"default, {murphy:.2%} by murphy")
    assert f1["default"] > 0.2, f"{env}: sonar F1 {f1['default']:.3f}"
