"""The sonar map of a continuous drive keeps the driven corridor free (docs/real-data.md): in
each shipped room, fewer than 2% of the blueprint-free cells within 0.5 m of the true path are
occupied in the default sonar LGM, while its walls are still found (F1 of the occupied cells
against the blueprint well above that of an empty map, 0)."""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis.align import blueprint_on
from analysis.build import BuildConfig, build_maps
from analysis.metrics import occupancy_confusion, path_corridor_share
from dflog.recording.reader import open_recording
from recorders.sim.session import simulate


@pytest.mark.slow
@pytest.mark.parametrize("env", ["env1", "env2", "env3", "env4"])
def test_default_sonar_map_keeps_the_driven_corridor_free(env: str, tmp_path: Path) -> None:
    path = tmp_path / f"{env}.mcap"
    simulate(env, path, seed=1, duration=60.0)
    rec = open_recording(path)
    result = build_maps(rec, BuildConfig(snapshot="end"))
    frame = result.report.frame
    truth = blueprint_on(rec.blueprint, frame)
    track = rec.poses("/pose/truth")
    sonar = result.grids["sonar"].prob
    share = path_corridor_share(sonar, truth, frame, track["x"].to_numpy(),
                                track["y"].to_numpy())
    assert share < 0.02, f"{env}: {share:.2%} of the corridor occupied"
    assert occupancy_confusion(sonar, truth)["f1"] > 0.3
