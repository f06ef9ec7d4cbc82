"""Acceptance on real data (docs/real-data.md): on each of the six shipped CARMEN logs, with the
default options, the laser map's occupied cells overlap OctoMap's (built from the same scans at
0.05 m, ``analysis.octomap_reference``) with IoU >= 0.90 at 1-cell tolerance and >= 0.60 at 0."""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis.octomap_reference import (
    occupancy_iou,
    occupied_centres,
    octomap_occupied,
    point_clouds,
    read_flaser,
)
from analysis.rebuild import BuildConfig, build_maps
from recorders.importers.carmen import import_carmen

pytest.importorskip("octomap")

CARMEN = Path(__file__).resolve().parent.parent / "recordings" / "carmen"
LOGS = ("intel", "aces", "seattle", "orebro", "belgioioso", "fhw")


@pytest.mark.slow
@pytest.mark.parametrize("name", LOGS)
def test_default_laser_map_matches_octomap(name: str, tmp_path: Path) -> None:
    log = CARMEN / f"{name}-corrected.log.gz"
    rec = tmp_path / f"{name}.mcap"
    import_carmen(log, rec)
    result = build_maps(rec, BuildConfig(snapshot="end"))
    ours = occupied_centres(result.grids["laser"])
    reference, _ = octomap_occupied(point_clouds(read_flaser(log)), 0.05)
    assert len(reference) > 5000  # a building's walls, not an empty tree
    exact, near = (occupancy_iou(ours, reference, tol, 0.05) for tol in (0, 1))
    assert near >= 0.90, f"{name}: IoU {near:.3f} at 1 cell"
    assert exact >= 0.60, f"{name}: IoU {exact:.3f} at 0 cells"
    # the grid covers what was mapped, not the pose box grown by the laser's 50-80 m range
    frame = result.report.frame
    assert frame.width * frame.height < 2.2e6
