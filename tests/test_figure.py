"""dflog figure and the study figures: figures of the expected layout, PNGs as saved."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from PIL import Image

from analysis.figures import block_means, grid_figure, map_panel, paired_plot, save_figure
from analysis.outputs import ProbabilityGrid
from dflog.app.cli import main
from dflog.world.blueprint import GridFrame

REPO = Path(__file__).resolve().parents[1]
ENV1_REC = REPO / "recordings" / "env1" / "env1.mcap"
ENV1_BLUEPRINT = REPO / "recordings" / "env1" / "blueprint.toml"
PNG = b"\x89PNG\r\n\x1a\n"


def test_dflog_figure_draws_the_seven_grids_of_a_recording(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "env1.png"
    assert main(["figure", str(REPO / "recordings" / "env1" / "env1.mcap"), "--out",
                 str(out)]) == 0
    assert "7 grids of env1.mcap" in capsys.readouterr().out
    assert out.read_bytes()[:8] == PNG
    width, height = Image.open(out).size
    assert width > 1.5 * height  # four panels a row, two rows
    assert main(["figure", "x.mcap", "--out", str(tmp_path / "x.jpg")]) == 2
    assert "expected a .png file" in capsys.readouterr().err


def test_map_panel_outlines_the_blueprint_walls_in_red(tmp_path: Path) -> None:
    frame = GridFrame(0.0, 0.0, 0.1, 20, 20)
    truth = np.zeros((20, 20), np.int8)
    truth[:, 10] = 100
    grid = ProbabilityGrid(np.full((20, 20), 0.5), np.ones((20, 20), bool), frame)
    out = save_figure(map_panel({"a": grid}, truth), tmp_path / "m.png")
    pixels = np.asarray(Image.open(out).convert("RGB")).astype(int)
    red = (pixels[..., 0] > 180) & (pixels[..., 1] < 90) & (pixels[..., 2] < 90)
    assert red.sum() > 50  # the wall's outline; a grey map has no red of its own


def test_paired_and_block_figures(tmp_path: Path) -> None:
    pairs = pl.DataFrame({"a": ["x", "x"], "b": ["y", "y"], "metric": ["f1", "brier"],
                          "mean": [0.1, -0.002], "low": [0.05, -0.003], "high": [0.15, 0.001],
                          "primary": [True, True], "verdict": ["a better", "equivalent"]})
    out = save_figure(paired_plot(pairs), tmp_path / "p.png")
    assert out.read_bytes()[:8] == PNG
    pixels = np.asarray(Image.open(out).convert("RGB")).astype(int)

    def near(colour: str) -> int:
        rgb = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)])
        return int((np.abs(pixels - rgb).sum(axis=2) < 30).sum())

    # Each verdict in its colour: the win in green, the tie in blue; red is in the legend
    # alone, one marker.
    legend_marker = near("#d62728")
    assert legend_marker > 0
    assert near("#2ca02c") > legend_marker + 20
    assert near("#1f77b4") > legend_marker + 20
    blocks = pl.DataFrame({"configuration": ["x", "y"], "recording": ["r", "r"],
                           "environment": ["env1", "env1"], "sample": ["P1", "P1"],
                           "truth": ["occupied", "occupied"], "cells": [4, 4],
                           "mean": [0.7, 0.6]})
    figure = block_means(blocks, ["x", "y"])
    assert save_figure(figure, tmp_path / "b.png").read_bytes()[:8] == PNG


def test_grid_figure_draws_a_grid_on_its_metric_extent() -> None:
    frame = GridFrame(-1.25, 2.0, 0.05, 30, 20)
    assert frame.extent == (-1.25, 0.25, 2.0, 3.0)
    prob = np.full((20, 30), 0.2)
    prob[0, 0] = 0.9  # the lowest row, drawn at the bottom
    known = np.ones((20, 30), bool)
    known[19, 29] = False
    grid = ProbabilityGrid(prob, known, frame)
    assert grid.extent == frame.extent
    figure = grid_figure(grid, title="a")
    ax = figure.axes[0]
    assert (*ax.get_xlim(), *ax.get_ylim()) == pytest.approx(grid.extent)
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_title()) == ("x (m)", "y (m)", "a")
    image = ax.get_images()[0]
    assert image.origin == "lower" and image.get_extent() == pytest.approx(grid.extent)
    shown = image.get_array()
    assert shown[0, 0] == 0.9 and shown.mask[19, 29] and not shown.mask[0, 0]
    assert len(figure.axes) == 2  # and the colour bar


def test_the_study_command_saves_every_figure_it_draws(tmp_path: Path) -> None:
    from types import SimpleNamespace

    from dflog.app.commands.study import write_figures

    frame = GridFrame(0.0, 0.0, 0.1, 8, 6)
    grid = ProbabilityGrid(np.full((6, 8), 0.3), np.ones((6, 8), bool), frame)
    pairs = pl.DataFrame({"a": ["x"], "b": ["y"], "metric": ["f1"], "mean": [0.1],
                          "low": [0.05], "high": [0.15], "primary": [True],
                          "verdict": ["a better"]})
    blocks = pl.DataFrame({"configuration": ["x"], "recording": ["r"], "environment": ["env1"],
                           "sample": ["P1"], "truth": ["free"], "cells": [4], "mean": [0.3]})
    outcome = SimpleNamespace(grids={"rooms/env1-s1.mcap": ({"x": grid},
                                                            np.zeros((6, 8), np.int8))},
                              pairs=pairs, blocks=blocks,
                              spec=SimpleNamespace(configurations=[SimpleNamespace(name="x")]))
    written = write_figures(outcome, tmp_path)
    assert written == ["figures/maps-env1-s1.png", "figures/paired.png",
                       "figures/table1-blocks.png"]
    assert all((tmp_path / name).read_bytes()[:8] == PNG for name in written)


@pytest.mark.parametrize("command", [
    ["figure", str(ENV1_REC)],
    ["metrics", str(ENV1_REC), "--workers", "1", "--no-progress"],
    ["score", str(ENV1_BLUEPRINT), "--blueprint", str(ENV1_BLUEPRINT)],
])
def test_an_output_in_a_missing_folder_is_refused_not_created(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], command: list[str]) -> None:
    # One rule for every command: the output may be created, its folder must exist.
    out = tmp_path / "no-such-folder" / ("f.png" if command[0] == "figure" else "t.md")
    assert main([*command, "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not out.parent.exists()
