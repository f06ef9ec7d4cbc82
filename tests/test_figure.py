"""dflog figure and the study figures: PNGs of the expected layout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from PIL import Image

from analysis.figures import block_means, map_panel, paired_plot
from analysis.outputs import ProbabilityGrid
from dflog.app.cli import main
from dflog.world.blueprint import GridFrame

REPO = Path(__file__).resolve().parents[1]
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
    out = map_panel({"a": grid}, truth, tmp_path / "m.png")
    pixels = np.asarray(Image.open(out).convert("RGB")).astype(int)
    red = (pixels[..., 0] > 180) & (pixels[..., 1] < 90) & (pixels[..., 2] < 90)
    assert red.sum() > 50  # the wall's outline; a grey map has no red of its own


def test_paired_and_block_figures(tmp_path: Path) -> None:
    pairs = pl.DataFrame({"a": ["x", "x"], "b": ["y", "y"], "metric": ["f1", "brier"],
                          "mean": [0.1, -0.002], "low": [0.05, -0.003], "high": [0.15, 0.001],
                          "primary": [True, True], "verdict": ["a better", "equivalent"]})
    out = paired_plot(pairs, tmp_path / "p.png")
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
    assert block_means(blocks, ["x", "y"], tmp_path / "b.png").read_bytes()[:8] == PNG
