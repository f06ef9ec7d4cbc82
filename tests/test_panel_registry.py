"""A new panel of the Rerun view is one registration (analysis/view/layout.py,
``register_panel``): a toy panel, registered here, is in the view's layout and its data in the
.rrd the view writes."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import rerun as rr
import rerun.blueprint as rrb
from support.view import read_rrd

from analysis.view import layout
from analysis.view.layout import Panel, register_panel
from analysis.view.render import ViewPlan, write_view

SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "env1" / "env1.mcap"


def toy_log(stream: rr.RecordingStream, plan: ViewPlan) -> None:
    """The toy panel's data: one line about the recording, from the view's own plan."""
    frame = plan.report.frame
    stream.log("/toy", rr.TextDocument(f"{plan.report.source}: {frame.width} x {frame.height} "
                                       "cells"), static=True)


@pytest.fixture
def toy_panel() -> Iterator[Panel]:
    panel = register_panel(Panel("plots", lambda contents: rrb.TextDocumentView(
        name="Toy", origin="/toy"), toy_log))
    yield panel
    layout.PANELS.remove(panel)  # the registry as it was


def _views(blueprint: rrb.Blueprint) -> list[list[str]]:
    return [[view.name for view in row.contents] for row in blueprint.root_container.contents]


def test_a_registered_panel_is_laid_out_and_logged(toy_panel: Panel, tmp_path: Path) -> None:
    plan = ViewPlan(SAMPLE)
    rows = _views(plan.layout())
    assert rows[-1][-1] == "Toy" and rows[-1][:-1] == [
        "Sonar ranges (m)", "MATCH (bits per cell) as the map grows",
        "Table 1 block means: conventional vs DF", "Events and notes"]
    report = write_view(SAMPLE, tmp_path / "env1.rrd")
    toy = read_rrd(tmp_path / "env1.rrd")["/toy"]
    frame = report.frame
    assert toy.static_value("TextDocument:text") == [
        f"env1.mcap: {frame.width} x {frame.height} cells"]


def test_the_shipped_layout_and_a_bad_row() -> None:
    rows = _views(ViewPlan(SAMPLE).layout())
    assert rows[0] == ["Blueprint (reference)", "Conventional (Stepan approach)", "Fused DF map",
                       "Fused DF map in 3D (Figure 5d)"]
    assert rows[1] == ["Sonar LGM", "Laser LGM", "DF sonar", "DF laser"]
    with pytest.raises(ValueError, match="panel row 'side'"):
        register_panel(Panel("side", lambda contents: None))
