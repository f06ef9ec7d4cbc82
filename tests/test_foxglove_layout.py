"""docs/foxglove-layout.json: a layout Foxglove imports (the keys it exports), whose every topic,
field and frame is one a shipped recording (or the grids.mcap of its build) has."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from analysis.rebuild.config import GRID_NAMES
from dflog.recording.contract import grid_topic
from dflog.recording.messages import Range
from dflog.recording.reader import open_recording

REPO = Path(__file__).resolve().parents[1]
LAYOUT = REPO / "docs" / "foxglove-layout.json"
SHIPPED = REPO / "recordings" / "env1" / "env1.mcap"
SONARS = {f"/sonar/s{k}" for k in range(1, 8)}


@pytest.fixture(scope="module")
def layout() -> dict:
    return json.loads(LAYOUT.read_text(encoding="utf-8"))


def panels(layout: dict, kind: str) -> list[dict]:
    """The configs of the panels of ``kind`` (ids are ``<kind>!<name>``)."""
    return [config for panel, config in layout["configById"].items()
            if panel.split("!")[0] == kind]


def leaves(tree: dict | str) -> list[str]:
    """The panel ids a Foxglove layout tree places."""
    if isinstance(tree, str):
        return [tree]
    return leaves(tree["first"]) + leaves(tree["second"])


def test_the_layout_has_what_foxglove_exports(layout: dict) -> None:
    assert set(layout) >= {"configById", "layout", "globalVariables", "userNodes"}
    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])
    assert [len(panels(layout, kind)) for kind in ("3D", "Plot", "RosOut")] == [1, 1, 1]


def test_every_topic_and_frame_it_names_is_in_a_shipped_recording(layout: dict) -> None:
    rec = open_recording(SHIPPED)
    derived = {grid_topic(name) for name in GRID_NAMES}  # what dflog build's grids.mcap has
    (three_d,) = panels(layout, "3D")
    shown = {topic for topic, settings in three_d["topics"].items() if settings["visible"]}
    assert shown >= {"/scan", "/pose", *SONARS}
    assert set(three_d["topics"]) <= set(rec.channels) | derived
    static = rec.transforms()
    frames = {t.child_frame_id for t in static} | {t.frame_id for t in static}
    frames |= {f for _, _, tf in rec.messages(["/tf"]) for t in tf.transforms
               for f in (t.frame_id, t.child_frame_id)}
    assert three_d["followTf"] in frames
    assert {key.removeprefix("frame:") for key in three_d["transforms"]} <= frames

    (plot,) = panels(layout, "Plot")
    paths = [path["value"].split(".") for path in plot["paths"]]
    assert {topic for topic, _ in paths} == SONARS
    assert {field for _, field in paths} == {"range"}
    assert "range" in Range.__dataclass_fields__  # the Range field the plot reads
    assert all(rec.channels[topic].schema_name == Range.TYPE for topic, _ in paths)

    (log,) = panels(layout, "RosOut")
    assert log["topicToRender"] == "/events" and "/events" in rec.channels


def test_the_grids_of_a_build_lie_in_the_frame_the_recordings_tf_starts_from(
        tmp_path: Path) -> None:
    # grids.mcap and the recording open together: the grids' frame is the parent of /tf, the
    # frame the poses (and so every mapped reading) are in
    from analysis import build_maps

    build_maps(SHIPPED, out_dir=tmp_path / "build")
    grids = open_recording(tmp_path / "build" / "grids.mcap")
    assert {topic for topic in grids.channels if topic.startswith("/grid/")} == {
        grid_topic(name) for name in GRID_NAMES}
    frames = {grid.frame_id for _, _, grid in grids.messages()
              if grid.TYPE == "nav_msgs/msg/OccupancyGrid"}
    rec = open_recording(SHIPPED)
    parents = {t.frame_id for _, _, tf in rec.messages(["/tf"]) for t in tf.transforms}
    assert frames == parents == set(rec.poses()["frame_id"].to_list()) == {"map"}
    assert {t.child_frame_id for _, _, tf in rec.messages(["/tf"]) for t in tf.transforms} == \
        {t.frame_id for t in rec.transforms()} == {"base_link"}
