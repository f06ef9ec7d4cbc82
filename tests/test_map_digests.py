"""The maps pinned to the bit: the sha256 of every grid's ``prob`` (float64) and ``known`` (bool)
arrays after a default build of each shipped room's recording and of the smallest shipped CARMEN
log (imported with the defaults, then built), against digests stored in
``tests/map_digests.json``.

Any change to the kernels, the build or the start-up path must leave these maps unchanged; a
change that is meant to move a map (a new model, a fixed bug) writes the file again with
``uv run python tests/test_map_digests.py`` and says why in its commit. The digests are of this
machine's floating point (x86-64, no fused multiply-add in the kernels).
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from pathlib import Path

import pytest

from analysis.rebuild import BuildConfig, BuildResult, build_maps
from recorders.importers.carmen import import_carmen

ROOT = Path(__file__).resolve().parent.parent
DIGESTS_FILE = Path(__file__).resolve().parent / "map_digests.json"
ROOMS = tuple(f"env{k}" for k in range(1, 7))
CARMEN_LOG = "orebro"  # the smallest shipped log: 237 scans, 99 kB

Digests = dict[str, dict[str, str]]


def grid_digests(result: BuildResult) -> Digests:
    """Per grid: its shape and the sha256 of its prob and known arrays (C order)."""
    digests: Digests = {}
    for name, grid in sorted(result.grids.items()):
        prob = grid.prob.astype("<f8", copy=False)
        digests[name] = {
            "shape": "x".join(map(str, grid.prob.shape)),
            "prob": hashlib.sha256(prob.tobytes(order="C")).hexdigest(),
            "known": hashlib.sha256(grid.known.astype(bool).tobytes(order="C")).hexdigest(),
        }
    return digests


def room_digests(room: str) -> Digests:
    return grid_digests(build_maps(ROOT / "recordings" / room / f"{room}.mcap", BuildConfig()))


def carmen_digests(folder: Path) -> Digests:
    recording = folder / f"{CARMEN_LOG}.mcap"
    import_carmen(ROOT / "recordings" / "carmen" / f"{CARMEN_LOG}-corrected.log.gz", recording)
    return grid_digests(build_maps(recording, BuildConfig()))


def _stored() -> dict[str, Digests]:
    return json.loads(DIGESTS_FILE.read_text())


@pytest.mark.parametrize("room", ROOMS)
def test_shipped_room_maps_are_unchanged(room: str) -> None:
    assert room_digests(room) == _stored()[room]


def test_carmen_maps_are_unchanged(tmp_path: Path) -> None:
    assert carmen_digests(tmp_path) == _stored()[f"carmen/{CARMEN_LOG}"]


if __name__ == "__main__":  # write the digests of the code as it stands
    with tempfile.TemporaryDirectory() as scratch:
        table = {room: room_digests(room) for room in ROOMS}
        table[f"carmen/{CARMEN_LOG}"] = carmen_digests(Path(scratch))
    DIGESTS_FILE.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
    print(f"wrote {DIGESTS_FILE}", file=sys.stderr)
