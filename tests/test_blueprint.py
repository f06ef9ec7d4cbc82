"""Blueprints: hand-counted rasterisation, TOML round trips, map_server files, bad input."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from PIL import Image

from dflog.errors import ConfigError
from dflog.world.blueprint import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    Blueprint,
    Feature,
    GridFrame,
    MapGrid,
    SampleBlock,
    load_blueprint,
    load_map_server,
    parse_blueprint,
    save_map_server,
)

SQUARE = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]]


def room_document(resolution: float = 0.1, cells: int = 14) -> dict[str, Any]:
    """A 1 m square room, walls 0.1 m thick on cell boundaries, grid from (-0.2, -0.2)."""
    return {
        "blueprint": {"name": "room", "start_cell": [cells // 2, cells // 2],
                      "segment_thickness": 0.1},
        "frame": {"origin_x": -0.2, "origin_y": -0.2, "resolution": resolution,
                  "width": cells, "height": cells},
        "feature": [{"name": "walls", "kind": "segment", "material": "wall", "points": SQUARE}],
    }


def parse(document: dict[str, Any]) -> Blueprint:
    return parse_blueprint(tomli_w.dumps(document), source="room.toml")


def counts(grid: MapGrid) -> tuple[int, int, int]:
    data = grid.data
    return int((data == OCCUPIED).sum()), int((data == FREE).sum()), int((data == UNKNOWN).sum())


def test_square_room_at_a_tenth_of_a_metre() -> None:
    # The wall at x = 0 covers [-0.05, 0.05]: it overlaps cols 1 ([-0.1, 0]) and 2 ([0, 0.1]);
    # x = 1 overlaps cols 11 and 12. Walls: the 12 x 12 ring of cells 1..12 minus its 8 x 8
    # inside = 80 cells; free: the inside, cols/rows 3..10 = 64; unknown: 196 - 144 = 52.
    grid = parse(room_document()).rasterise()
    assert grid.data.shape == (14, 14) and grid.data.dtype == np.int8
    assert counts(grid) == (80, 64, 52)
    assert (grid.data[3:11, 3:11] == FREE).all()
    assert (grid.data[1:13, 1:3] == OCCUPIED).all() and (grid.data[1:13, 11:13] == OCCUPIED).all()
    assert (grid.data[0] == UNKNOWN).all() and (grid.data[:, 13] == UNKNOWN).all()
    assert (grid.resolution, grid.origin_x, grid.origin_y) == (0.1, -0.2, -0.2)


def test_square_room_rasterised_finer() -> None:
    # At 0.05 m the frame keeps its 1.4 m extent (28 cells). The wall at x = 0 ([-0.05, 0.05])
    # overlaps cols 3 and 4 only (col 2 ends exactly at -0.05: touching is not covering), x = 1
    # cols 23 and 24: ring 3..24 (22 x 22 = 484) minus 18 x 18 inside = 160; unknown 784 - 484.
    grid = parse(room_document()).rasterise(0.05)
    assert grid.data.shape == (28, 28)
    assert counts(grid) == (160, 324, 300)


def test_polygons_are_filled_and_cover_the_cells_they_overlap() -> None:
    document = room_document(resolution=0.05, cells=28)
    box = {"kind": "polygon", "material": "obstacle"}
    document["feature"] += [
        # 0.2 x 0.2 m on cell edges: exactly 4 x 4 cells.
        {**box, "name": "aligned", "points": [[0.1, 0.1], [0.3, 0.1], [0.3, 0.3], [0.1, 0.3]]},
        # Shifted by 0.01 m: it overlaps 5 x 5 cells.
        {**box, "name": "shifted", "points": [[0.61, 0.61], [0.81, 0.61], [0.81, 0.81],
                                             [0.61, 0.81]]},
    ]
    bp = parse(document)
    grid = bp.rasterise()
    frame = bp.frame
    col, row = frame.cell_of(0.1, 0.1)
    assert (int(col), int(row)) == (6, 6)
    assert (grid.data[6:10, 6:10] == OCCUPIED).all()
    assert (grid.data[5, 5:11] == FREE).all() and (grid.data[10, 5:11] == FREE).all()
    assert (grid.data[16:21, 16:21] == OCCUPIED).all()
    assert (grid.data[15, 15:22] == FREE).all() and (grid.data[21, 15:22] == FREE).all()
    assert counts(grid)[0] == 160 + 16 + 25


def test_a_thin_diagonal_wall_does_not_leak() -> None:
    document = room_document()
    document["blueprint"]["start_cell"] = [4, 4]
    document["blueprint"]["segment_thickness"] = 0.001
    document["feature"][0]["points"] = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]
    grid = parse(document).rasterise()
    x, y = GridFrame(-0.2, -0.2, 0.1, 14, 14).cell_centre(*np.meshgrid(np.arange(14),
                                                                       np.arange(14)))
    assert (grid.data[x + y > 1.1] != FREE).all()
    assert (grid.data[(x > 0.05) & (y > 0.05) & (x + y < 0.9)] == FREE).all()
    assert (grid.data == UNKNOWN).sum() > 0


def test_glass_and_absorbent_surfaces_are_boundaries() -> None:
    document = room_document()
    document["feature"] = [
        {"kind": "segment", "material": "wall", "points": SQUARE[:4]},
        {"kind": "segment", "material": "glass", "points": [[0.0, 1.0], [0.0, 0.5]]},
        {"kind": "segment", "material": "absorbent", "points": [[0.0, 0.5], [0.0, 0.0]]},
    ]
    assert counts(parse(document).rasterise()) == (80, 64, 52)


def test_start_inside_a_feature_is_an_error() -> None:
    document = room_document()
    document["blueprint"]["start_cell"] = [2, 5]
    with pytest.raises(ConfigError, match=r"start cell \(2, 5\) is inside a feature"):
        parse(document).rasterise()


def test_start_pose_is_the_start_cell_centre() -> None:
    document = room_document()
    document["blueprint"]["start_theta_deg"] = 90.0
    x, y, theta = parse(document).start_pose()
    assert (x, y, theta) == pytest.approx((-0.2 + 7.5 * 0.1, -0.2 + 7.5 * 0.1, math.pi / 2))


def test_clearance_to_features() -> None:
    document = room_document()
    document["feature"] = [
        {"kind": "segment", "material": "wall", "points": [[0.0, 0.0], [1.0, 0.0]]},
        {"kind": "polygon", "material": "obstacle",
         "points": [[2.0, 2.0], [3.0, 2.0], [3.0, 3.0], [2.0, 3.0]]},
    ]
    bp = parse(document)
    # 0.55 m above a 0.1 m thick wall; 0.95 m past its end; inside the box; 1 m right of it.
    points = np.array([[0.5, 0.55], [1.95, 0.0], [2.5, 2.5], [4.0, 2.5]])
    assert bp.clearance(points) == pytest.approx([0.5, 0.9, 0.0, 1.0])


def test_samples_stations_and_paths_round_trip() -> None:
    document = room_document()
    document["blueprint"]["description"] = "a test room"
    document["blueprint"]["start_theta_deg"] = 12.5
    document["sample"] = [{"name": "Q1", "row": 3, "col": 3, "rows": 2, "cols": 4,
                           "truth": "free"},
                          {"name": "Q2", "row": 1, "col": 1, "rows": 1, "cols": 2,
                           "truth": "occupied", "added": True}]
    document["station"] = [{"x": 0.5, "y": 0.5, "theta_deg": 90.0},
                           {"x": 0.3, "y": 0.7, "theta_deg": -45}]
    document["path"] = [{"name": "loop", "waypoints": [[0.3, 0.3], [0.7, 0.3], [0.7, 0.7]]}]
    bp = parse(document)
    assert bp.samples == [SampleBlock("Q1", 3, 3, 2, 4, "free"),
                          SampleBlock("Q2", 1, 1, 1, 2, "occupied", added=True)]
    assert not bp.samples[0].added  # a block is the paper's unless it says otherwise
    assert bp.samples[0].size == 8
    assert bp.samples[0].cells == (slice(3, 5), slice(3, 7))
    assert bp.stations == pytest.approx(np.array([[0.5, 0.5, math.pi / 2],
                                                  [0.3, 0.7, -math.pi / 4]]))
    assert bp.paths[0].name == "loop" and bp.paths[0].waypoints.shape == (3, 2)
    assert bp.features == [Feature("segment", "wall", np.array(SQUARE), "walls")]
    again = parse_blueprint(bp.to_toml())
    assert again == bp
    assert again.to_toml() == bp.to_toml()
    assert again.features == bp.features and again.paths == bp.paths
    assert np.array_equal(again.stations, bp.stations)
    assert again.samples == bp.samples
    # Only an added block writes the key.
    assert bp.to_toml().count("added = true") == 1 and "added = false" not in bp.to_toml()
    assert (again.start_theta, again.description) == (bp.start_theta, "a test room")


def test_map_server_files_byte_for_byte(tmp_path: Path) -> None:
    # Row 0 is the bottom of the map, so it is the last image row.
    data = np.array([[100, 0, -1], [0, 0, 100]], np.int8)
    grid = MapGrid(data, 0.05, -1.5, 2.25)
    save_map_server(grid, tmp_path / "tiny.yaml")
    assert (tmp_path / "tiny.pgm").read_bytes() == b"P5\n3 2\n255\n" + bytes(
        [254, 254, 0, 0, 254, 205])
    assert (tmp_path / "tiny.yaml").read_text() == (
        "image: tiny.pgm\nmode: trinary\nresolution: 0.05\norigin: [-1.5, 2.25, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    again = load_map_server(tmp_path / "tiny.yaml")
    assert again == grid
    save_map_server(again, tmp_path / "again.yaml")
    assert (tmp_path / "again.pgm").read_bytes() == (tmp_path / "tiny.pgm").read_bytes()


def test_map_server_thresholds_on_percentages(tmp_path: Path) -> None:
    # 19 % < free_thresh 19.6 % is free; 20..65 % unknown; 66 % > 65 % occupied.
    grid = MapGrid(np.array([[19, 20, 65, 66]], np.int8), 0.1, 0.0, 0.0)
    save_map_server(grid, tmp_path / "p.yaml")
    assert load_map_server(tmp_path / "p.yaml").data.tolist() == [[FREE, -1, -1, OCCUPIED]]


def test_blueprint_from_map_server_and_its_toml_form(tmp_path: Path) -> None:
    room = parse(room_document()).rasterise()
    save_map_server(room, tmp_path / "room.yaml")
    bp = load_blueprint(tmp_path / "room.yaml")
    assert bp.name == "room" and bp.features == [] and bp.raster == room
    assert bp.start_cell == (6, 6)  # the free cell nearest the centre (6.5, 6.5), first found
    assert bp.rasterise() == room
    finer = bp.rasterise(0.05)
    assert finer.data.shape == (28, 28)
    assert np.array_equal(finer.data, np.repeat(np.repeat(room.data, 2, axis=0), 2, axis=1))
    text = bp.to_toml()
    assert "#" * 12 in text and "?" * 14 in text
    assert parse_blueprint(text) == bp
    assert parse_blueprint(text).rasterise() == room


def test_map_server_png_colour_alpha_negate_and_scale(tmp_path: Path) -> None:
    # Grey levels as (r, g, b, a): mean of the colour channels; a transparent pixel is unknown.
    pixels = np.array([[[0, 0, 0, 255], [250, 254, 255, 255], [128, 128, 128, 255],
                        [0, 0, 0, 0]]], np.uint8)
    Image.fromarray(pixels, "RGBA").save(tmp_path / "map.png")
    yaml = "image: map.png\nresolution: 0.1\norigin: [0, 0, 0]\n"
    (tmp_path / "trinary.yaml").write_text(yaml + "# comment\nmode: trinary\n")
    assert load_map_server(tmp_path / "trinary.yaml").data.tolist() == [[100, 0, -1, -1]]
    (tmp_path / "negate.yaml").write_text(yaml + "negate: 1\n")
    assert load_map_server(tmp_path / "negate.yaml").data.tolist() == [[0, 100, -1, -1]]
    # 128: p = 127 / 255; 99 (p - 0.196) / (0.65 - 0.196) = 65.9 -> 66.
    (tmp_path / "scale.yaml").write_text(yaml + "mode: scale\n")
    assert load_map_server(tmp_path / "scale.yaml").data.tolist() == [[100, 0, 66, -1]]
    Image.fromarray(np.array([[0, 100, 101, 255]], np.uint8), "L").save(tmp_path / "raw.png")
    (tmp_path / "raw.yaml").write_text("image: raw.png\nmode: raw\nresolution: 0.1\n"
                                       "origin: [0.0, 0.0, 0.0]\n")
    assert load_map_server(tmp_path / "raw.yaml").data.tolist() == [[0, 100, -1, -1]]


@pytest.mark.parametrize(("text", "message"), [
    ("image: m.pgm\nresolution 0.1\n", r"bad\.yaml:2: not valid YAML"),
    ("resolution: 0.1\norigin: [0, 0, 0]\n", r"bad\.yaml: image: missing"),
    ("image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n",
     r"resolution: expected a finite number > 0, got -1"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0]\n", r"origin: expected \[x, y, yaw\]"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0.5]\n", r"a rotated map"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, a, 0]\n",
     r"bad\.yaml: origin: expected \[x, y, yaw\], finite numbers, got \[0, 'a', 0\]"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nmode: fancy\n", r"mode: expected"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n", r"bad\.yaml: image: no such file "
                                                             r".*m\.pgm$"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nfree_thresh: low\n",
     r"bad\.yaml: free_thresh: expected a number in \[0, 1\], got 'low'"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\noccupied_thresh: 1.5\n",
     r"bad\.yaml: occupied_thresh: expected a number in \[0, 1\], got 1\.5"),
    ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nfree_thresh: 0.7\n",
     r"bad\.yaml: free_thresh: 0\.7 must be below occupied_thresh 0\.65"),
])
def test_bad_map_server_files(tmp_path: Path, text: str, message: str) -> None:
    (tmp_path / "bad.yaml").write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_map_server(tmp_path / "bad.yaml")


def test_an_unreadable_map_image_is_named(tmp_path: Path) -> None:
    (tmp_path / "cut.pgm").write_bytes(b"P5\n2 2\n255\nab")  # two of four pixels
    (tmp_path / "cut.yaml").write_text("image: cut.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(ConfigError, match=r"cut\.pgm: cannot read map image \(image file is "
                                         r"truncated"):
        load_map_server(tmp_path / "cut.yaml")


def edit(change: dict[str, Any]) -> dict[str, Any]:
    document = room_document()
    for dotted, value in change.items():
        *parents, key = dotted.split(".")
        target: Any = document
        for part in parents:
            target = target[int(part)] if part.isdigit() else target[part]
        if value is ...:
            del target[key]
        else:
            target[key] = value
    return document


SAMPLE = {"name": "Q", "row": 0, "col": 0, "rows": 2, "cols": 2, "truth": "free"}


@pytest.mark.parametrize(("change", "message"), [
    ({"frame.resolution": ...}, r"frame\.resolution: missing key"),
    ({"frame.resolution": 0}, r"frame\.resolution: expected a number > 0"),
    ({"frame.width": 0}, r"frame\.width: expected an integer >= 1"),
    ({"frame.depth": 3}, r"frame\.depth: unknown key"),
    ({"blueprint.start_cell": [20, 3]}, r"blueprint\.start_cell: \[20, 3\] lies outside"),
    ({"blueprint.start_cell": [1.5, 3]}, r"blueprint\.start_cell: expected \[col, row\]"),
    ({"blueprint.segment_thickness": 0}, r"blueprint\.segment_thickness: expected a number > 0"),
    ({"feature.0.material": "wood"}, r"feature\[0\]\.material: expected one of 'wall'"),
    ({"feature.0.kind": "circle"}, r"feature\[0\]\.kind: expected one of 'segment'"),
    ({"feature.0.kind": "polygon", "feature.0.points": [[0, 0], [1, 1]]},
     r"feature\[0\]\.points: expected a list of at least 3"),
    ({"feature.0.points": [[0, 0], [1, "a"]]}, r"feature\[0\]\.points\[1\]: expected \[x, y\]"),
    ({"sample": [{**SAMPLE, "row": 13}]}, r"sample\[0\]\.rows: rows 13\.\.14 leave the grid"),
    ({"sample": [{**SAMPLE, "cols": 15}]}, r"sample\[0\]\.cols: cols 0\.\.14 leave the grid"),
    ({"sample": [{**SAMPLE, "truth": "wall"}]}, r"sample\[0\]\.truth: expected one of"),
    ({"sample": [SAMPLE, SAMPLE]}, r"sample\[1\]\.name: 'Q' is named twice"),
    ({"sample": [{**SAMPLE, "added": 1}]}, r"sample\[0\]\.added: expected true or false, got 1"),
    ({"sample": [{**SAMPLE, "paper": False}]},
     r"sample\[0\]\.paper: unknown key \(expected one of: added, col, "),
    ({"station": [{"x": 0.5, "y": 0.5}]}, r"station\[0\]\.theta_deg: missing key"),
    ({"path": [{"name": "p", "waypoints": [[0, 0]]}]}, r"path\[0\]\.waypoints: expected a list"),
    ({"raster": {"rows": ["." * 14] * 14}}, r"raster: a blueprint is either"),
    ({"feature": ..., "raster": {"rows": ["." * 14] * 13}}, r"raster\.rows: expected 14 strings"),
    ({"feature": ..., "raster": {"rows": ["." * 13] + ["." * 14] * 13}},
     r"raster\.rows\[0\]: expected a string of 14 characters"),
    ({"feature": ..., "raster": {"rows": ["." * 13 + "x"] + ["." * 14] * 13}},
     r"raster\.rows\[0\]: unexpected character\(s\) 'x'"),
])
def test_bad_blueprint_names_file_and_key(change: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=r"^room\.toml: " + message):
        parse(edit(change))


def test_toml_syntax_error_and_unreadable_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"x\.toml: TOML syntax error: .*line 4"):
        parse_blueprint('[blueprint]\nname = "a"\nstart_cell = [1,\n[frame]\n', "x.toml")
    with pytest.raises(ConfigError, match=r"nothing\.toml: cannot read blueprint"):
        load_blueprint(tmp_path / "nothing.toml")
