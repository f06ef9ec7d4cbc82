"""dflog score: any map against a blueprint (docs/metrics.md, "Scoring any map").

The map_server modes against hand-computed probabilities, the transform --align finds on a
saved map moved by a known one, every bad input as one line and exit status 2 with nothing
written, and every shipped room's build scoring as dflog metrics scores it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from PIL import Image

from analysis.metrics import BOUNDARY_NAMES
from analysis.outputs import ProbabilityGrid
from analysis.register import Transform
from analysis.score import place, read_map_server, truth_grid
from dflog.app.cli import main
from dflog.world.blueprint import GridFrame, load_blueprint, save_map_server
from dflog.world.environments import RECORDINGS

ENV1 = RECORDINGS / "env1" / "blueprint.toml"
ROOMS = ("env1", "env2", "env3", "env4", "env5", "env6")

# A 3 x 2 image, top row first: the pixel values and what map_server makes of each.
PIXELS = np.array([[0, 100, 205], [254, 128, 50]], np.uint8)


def write_map(folder: Path, mode: str | None = "trinary", negate: int = 0,
              pixels: np.ndarray = PIXELS, name: str = "tiny", image: str | None = None,
              origin: str = "[1.0, 2.0, 0.0]", drop: str = "") -> Path:
    """A map_server YAML + PGM (``image`` names another image file instead)."""
    if image is None:
        image = f"{name}.pgm"
        height, width = pixels.shape
        (folder / image).write_bytes(f"P5\n{width} {height}\n255\n".encode() + pixels.tobytes())
    keys = {"image": image, "resolution": "0.1", "origin": origin, "negate": str(negate),
            "occupied_thresh": "0.65", "free_thresh": "0.196"}
    if mode is not None:
        keys["mode"] = mode
    text = "".join(f"{key}: {value}\n" for key, value in keys.items() if key != drop)
    path = folder / f"{name}.yaml"
    path.write_text(text, encoding="utf-8")
    return path


# rows bottom first (grid row 0 is the image's last row); nan = unknown
MODES = {
    # p = (255 - v) / 255 > 0.65 occupied, < 0.196 free, else unknown
    ("trinary", 0): [[0.0, math.nan, 1.0], [1.0, math.nan, math.nan]],
    # between the thresholds: round(99 (p - 0.196) / (0.65 - 0.196)) percent
    ("scale", 0): [[0.0, 0.66, 1.0], [1.0, 0.90, 0.0]],
    # negate: p = v / 255
    ("trinary", 1): [[1.0, math.nan, math.nan], [0.0, math.nan, 1.0]],
    ("scale", 1): [[1.0, 0.67, 0.0], [0.0, 0.43, 1.0]],
    # raw: the value itself when 0..100, negate or not
    ("raw", 0): [[math.nan, math.nan, 0.5], [0.0, 1.0, math.nan]],
    ("raw", 1): [[math.nan, math.nan, 0.5], [0.0, 1.0, math.nan]],
}


@pytest.mark.parametrize(("mode", "negate"), list(MODES))
def test_map_server_modes_give_the_hand_computed_probabilities(
        tmp_path: Path, mode: str, negate: int) -> None:
    grid = read_map_server(write_map(tmp_path, mode, negate))
    expected = np.array(MODES[mode, negate])
    assert grid.frame == GridFrame(1.0, 2.0, 0.1, 3, 2)
    assert np.array_equal(grid.known, ~np.isnan(expected))
    assert np.array_equal(grid.prob, np.where(np.isnan(expected), 0.5, expected))


def test_the_mode_defaults_to_trinary(tmp_path: Path) -> None:
    assert np.array_equal(read_map_server(write_map(tmp_path, None)).prob,
                          read_map_server(write_map(tmp_path, "trinary", name="t")).prob)


def moved_map(folder: Path, transform: Transform) -> Path:
    """env1's blueprint raster saved as map_server files in a frame of its own: the map's
    point p is the blueprint's point ``transform(p)``."""
    raster = load_blueprint(ENV1).rasterise()
    reference = truth_grid(raster.data, raster.frame)
    moved = place(reference, transform.inverse(), GridFrame(-8.0, -8.0, 0.05, 320, 320))
    path = folder / "moved.yaml"
    save_map_server(moved.to_map_grid(), path)
    return path


def scores(path: Path) -> dict[tuple[str, str], float]:
    frame = pl.read_csv(path)
    return {(row["grid"], row["metric"]): row["value"] for row in frame.iter_rows(named=True)}


@pytest.mark.slow
def test_align_finds_a_known_transform(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    truth = Transform(0.73, -0.41, math.radians(7.0))
    out = tmp_path / "s.csv"
    assert main(["score", str(moved_map(tmp_path, truth)), "--blueprint", str(ENV1),
                 "--align", "--out", str(out)]) == 0
    values = scores(out)
    assert abs(values["moved", "transform_x_m"] - 0.73) <= 0.05
    assert abs(values["moved", "transform_y_m"] + 0.41) <= 0.05
    assert abs(values["moved", "transform_yaw_deg"] - 7.0) <= 0.5
    assert values["moved", "align_within_one_cell"] > 0.99
    assert values["moved", "align_chamfer_mean_m"] < 0.01
    # the blueprint itself, moved and brought back: its faces are all found
    assert values["moved", "boundary_f_k1"] > 0.99
    assert "transform found x +0.73" in capsys.readouterr().err


def test_a_given_transform_scores_like_the_map_on_the_blueprints_frame(tmp_path: Path) -> None:
    truth = Transform(0.5, 0.25, math.radians(90.0))
    out = tmp_path / "s.csv"
    assert main(["score", str(moved_map(tmp_path, truth)), "--blueprint", str(ENV1),
                 "--transform", "0.5,0.25,90", "--out", str(out)]) == 0
    values = scores(out)
    assert values["moved", "transform_yaw_deg"] == pytest.approx(90.0)
    # a quarter turn at one cell size moves every cell centre onto a cell centre
    assert values["moved", "f1"] == 1.0
    assert values["moved", "align_within_one_cell"] == 1.0


def test_without_recording_or_stations_the_boundary_scores_are_nan(tmp_path: Path) -> None:
    raster = load_blueprint(ENV1).rasterise()
    blueprint_yaml = tmp_path / "bp.yaml"
    save_map_server(raster, blueprint_yaml)  # a map_server blueprint has no stations
    out = tmp_path / "s.md"
    assert main(["score", str(blueprint_yaml), "--blueprint", str(blueprint_yaml),
                 "--out", str(out)]) == 0
    text = out.read_text()
    assert "| boundary_f_k1 | n/a |" in text and "| f1 | 1 |" in text
    assert "boundary scores NaN: no recording (--recording) and no stations" in text


def _bmp(folder: Path) -> str:
    Image.fromarray(PIXELS).save(folder / "tiny.bmp")
    return "tiny.bmp"


def _noise(folder: Path) -> Path:
    """20 m x 20 m of scattered occupied cells: nothing like a room."""
    pixels = np.where(np.random.default_rng(1).random((400, 400)) < 0.05, 0, 254)
    return write_map(folder, pixels=pixels.astype(np.uint8), name="noise")


BAD = {
    "missing key": (lambda d: write_map(d, drop="negate"), [], "tiny.yaml: missing negate"),
    "missing image key": (lambda d: write_map(d, drop="image"), [], "image: missing"),
    "missing image": (lambda d: write_map(d, image="gone.pgm"), [], "no such file"),
    "not PGM or PNG": (lambda d: write_map(d, image=_bmp(d)), [],
                       "tiny.bmp: not a PGM or PNG image"),
    "rotated origin": (lambda d: write_map(d, origin="[0.0, 0.0, 0.5]"), [],
                       "a rotated map (yaw 0.5) is not supported"),
    "empty": (lambda d: write_map(d, pixels=np.full((2, 3), 205, np.uint8)), [],
              "an empty map (3 x 2 cells, none known)"),
    "shares nothing": (lambda d: write_map(d, origin="[100.0, 100.0, 0.0]"), [],
                       "do not overlap"),
    "no overlap to align": (_noise, ["--align"], "--align found no overlap"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_line_exit_2_and_nothing_written(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    make, extra, message = BAD[case]
    path = make(tmp_path)
    out = tmp_path / "out" / "s.csv"
    out.parent.mkdir()
    assert main(["score", str(path), "--blueprint", str(ENV1), "--out", str(out),
                 *extra]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("dflog score: error: ") and message in lines[0]
    assert str(path.name) in lines[0] or case == "not PGM or PNG"
    assert list(out.parent.iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize("room", ROOMS)
def test_a_build_scores_as_dflog_metrics_scores_it(tmp_path: Path, room: str) -> None:
    recording = RECORDINGS / room / f"{room}.mcap"
    assert main(["build", str(recording), "--out", str(tmp_path / "build")]) == 0
    assert main(["score", str(tmp_path / "build"), "--blueprint", str(recording),
                 "--recording", str(recording), "--out", str(tmp_path / "s.csv")]) == 0
    assert main(["metrics", str(recording), "--out", str(tmp_path / "m.csv"), "--workers", "1",
                 "--no-progress"]) == 0
    scored, measured = scores(tmp_path / "s.csv"), scores(tmp_path / "m.csv")
    assert {grid for grid, _ in scored} == {"conventional", "df_laser", "df_sonar", "fused",
                                           "laser", "sonar"}
    # the build folder's .npz holds the build's own float64 probabilities: exactly equal
    for key, value in scored.items():
        reference = measured[key]
        assert value == reference or (math.isnan(value) and math.isnan(reference)), key
    assert not any(math.isnan(scored["fused", name]) for name in BOUNDARY_NAMES)


def test_a_grid_placed_by_identity_is_itself() -> None:
    frame = GridFrame(0.0, 0.0, 0.1, 3, 2)
    grid = ProbabilityGrid(np.array([[0.1, 0.9, 0.5], [0.2, 0.8, 0.3]]),
                           np.array([[True, True, False], [True, True, True]]), frame)
    placed = place(grid, Transform(), frame)
    assert np.array_equal(placed.prob, grid.prob) and np.array_equal(placed.known, grid.known)


def test_a_map_that_is_a_fifo_is_named_for_what_it_is(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import os

    fifo = tmp_path / "map.yaml"
    os.mkfifo(fifo)
    assert main(["score", str(fifo), "--blueprint", str(ENV1), "--out",
                 str(tmp_path / "s.md")]) == 2
    assert capsys.readouterr().err == (f"dflog score: error: {fifo}: a named pipe (FIFO), "
                                       "expected a map file (a regular file)\n")
