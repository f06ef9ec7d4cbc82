"""dflog compare: two maps cell by cell, on hand-made grids whose overlaps are counted by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.outputs import ProbabilityGrid
from analysis.register import Transform
from analysis.score import compare
from dflog.app.cli import main
from dflog.world.blueprint import GridFrame, MapGrid, save_map_server

FRAME = GridFrame(0.0, 0.0, 0.1, 8, 6)


def grid(occupied: list[tuple[int, int]], unknown: list[tuple[int, int]] = ()) -> ProbabilityGrid:
    """Free everywhere but the (row, col) cells given occupied or unknown."""
    prob = np.zeros((FRAME.height, FRAME.width))
    known = np.ones(prob.shape, bool)
    for cell in occupied:
        prob[cell] = 1.0
    for cell in unknown:
        prob[cell], known[cell] = 0.5, False
    return ProbabilityGrid(prob, known, FRAME)


def test_iou_counts_exact_and_one_cell_matches() -> None:
    # A: a wall of 4 cells; B: the same wall, two of its cells one row up, and one stray cell
    a = grid([(2, 1), (2, 2), (2, 3), (2, 4)])
    b = grid([(2, 1), (2, 2), (3, 3), (3, 4), (5, 7)])
    values = compare(a, b).values
    # exact: 2 shared of 4 + 5 - 2 = 7
    assert values["occupied_iou_k0"] == pytest.approx(2 / 7)
    # one cell: A's 4 all matched, B's 4 of 5 (not the stray): matched (4 + 4) / 2 = 4,
    # IoU 4 / (4 + 5 - 4)
    assert values["occupied_iou_k1"] == pytest.approx(4 / 5)
    assert values["occupied_both_cells"] == 2.0
    # free: A has 48 - 4 = 44 free, B 43, both 48 - 7 = 41; union 46
    assert values["free_iou"] == pytest.approx(41 / 46)
    assert values["known_agreement"] == 1.0
    assert values["state_agreement"] == pytest.approx((41 + 2) / 48)  # free and occupied alike


def test_unknown_cells_count_in_known_agreement_only() -> None:
    a = grid([(0, 0)], unknown=[(5, 5), (5, 6)])
    b = grid([(0, 0)], unknown=[(5, 6), (5, 7)])
    values = compare(a, b).values
    assert values["known_agreement"] == pytest.approx(46 / 48)   # (5, 5) and (5, 7) differ
    assert values["state_agreement"] == 1.0                       # on the 45 both know
    assert values["occupied_iou_k0"] == 1.0


def test_a_given_transform_moves_b_onto_a() -> None:
    a = grid([(2, 1), (2, 2), (2, 3)])
    b = grid([(1, 1), (1, 2), (1, 3)])  # the same wall a row (0.1 m) lower
    values = compare(a, b, Transform(0.0, 0.1, 0.0)).values
    assert values["occupied_iou_k0"] == 1.0
    assert values["transform_y_m"] == 0.1 and values["align_within_one_cell"] == 1.0


@pytest.mark.slow  # matplotlib loads
def test_the_command_prints_the_table_and_draws_the_figure(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name, wall_row in (("a", 2), ("b", 3)):
        data = np.zeros((FRAME.height, FRAME.width), np.int8)
        data[wall_row, 1:5] = 100
        save_map_server(MapGrid(data, 0.1, 0.0, 0.0), tmp_path / f"{name}.yaml")
    figure = tmp_path / "diff.png"
    assert main(["compare", str(tmp_path / "a.yaml"), str(tmp_path / "b.yaml"),
                 "--figure", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "| occupied_iou_k0 | 0 |" in out and "| occupied_iou_k1 | 1 |" in out
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_maps_that_share_nothing_are_refused(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    data = np.zeros((FRAME.height, FRAME.width), np.int8)
    save_map_server(MapGrid(data, 0.1, 0.0, 0.0), tmp_path / "a.yaml")
    save_map_server(MapGrid(data, 0.1, 50.0, 50.0), tmp_path / "b.yaml")
    figure = tmp_path / "diff.png"
    assert main(["compare", str(tmp_path / "a.yaml"), str(tmp_path / "b.yaml"),
                 "--figure", str(figure)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "b.yaml onto" in err[0] and "share nothing" in err[0]
    assert not figure.exists()
