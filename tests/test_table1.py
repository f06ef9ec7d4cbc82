"""Table 1: block statistics, both standard-deviation formulas, layout, user sample files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from analysis.table1 import (
    block_statistics,
    load_sample_blocks,
    standard_deviation,
    table1_frame,
    table1_rows,
    to_csv,
    to_markdown,
)
from dflog.errors import ConfigError, DflogError
from dflog.world.blueprint import GridFrame, SampleBlock


def test_sample_standard_deviation_and_the_paper_misprint() -> None:
    values = np.array([0.2, 0.4, 0.6])   # mean 0.4, sum of squares 0.08, n - 1 = 2
    assert standard_deviation(values) == pytest.approx(0.2)
    assert standard_deviation(values, "paper-misprint") == pytest.approx(math.sqrt(0.08) / 2)
    assert math.isnan(standard_deviation(np.array([0.7])))
    with pytest.raises(ConfigError, match="expected one of sample, paper-misprint"):
        standard_deviation(values, "population")


def test_block_statistics_take_exactly_the_block() -> None:
    prob = np.zeros((4, 5))
    prob[1:3, 2:5] = [[0.2, 0.4, 0.6], [0.2, 0.4, 0.6]]
    total, mean, std = block_statistics(prob, 1, 2, 2, 3)
    assert total == 6
    assert mean == pytest.approx(0.4)
    assert std == pytest.approx(math.sqrt(0.16 / 5))


def test_blocks_in_blueprint_cells_are_carried_onto_a_finer_grid() -> None:
    blueprint_frame = GridFrame(0.0, 0.0, 0.1, 4, 4)
    grid_frame = GridFrame(0.0, 0.0, 0.05, 8, 8)
    conventional = np.full((8, 8), 0.5)
    conventional[2:4, 2:4] = 0.9              # blueprint cell (row 1, col 1) = 2 x 2 grid cells
    fused = np.where(conventional > 0.5, 1.0, 0.5)
    blocks = [SampleBlock("P1", 1, 1, 1, 1, "occupied"),
              SampleBlock("P2", 0, 0, 2, 2, "free", added=True)]
    rows = table1_rows("r.mcap", "env1", conventional, fused, grid_frame, blocks,
                       blueprint_frame)
    assert rows[0] == {"recording": "r.mcap", "environment": "env1", "sample": "P1",
                       "added": False, "total_cells": 4, "conventional_mean": pytest.approx(0.9),
                       "conventional_std": pytest.approx(0.0), "df_mean": 1.0, "df_std": 0.0}
    # P2: 16 cells, 4 of them 0.9 and 12 of them 0.5 -> mean 0.6; squares 4*.09 + 12*.01 = .48
    assert rows[1]["total_cells"] == 16 and rows[1]["added"] is True
    assert rows[1]["conventional_mean"] == pytest.approx(0.6)
    assert rows[1]["conventional_std"] == pytest.approx(math.sqrt(0.48 / 15))


def test_a_block_outside_the_grid_is_a_clear_error() -> None:
    with pytest.raises(DflogError, match=r"sample block H3 .* lies outside the grid"):
        table1_rows("r.mcap", "env3", np.zeros((4, 4)), np.zeros((4, 4)),
                    GridFrame(0.0, 0.0, 0.1, 4, 4), [SampleBlock("H3", 3, 0, 2, 2, "free")],
                    GridFrame(0.0, 0.0, 0.1, 8, 8))


def _table() -> list[dict[str, object]]:
    def row(rec: str, env: str, sample: str, cells: int, values: tuple[float, ...]) -> dict:
        return {"recording": rec, "environment": env, "sample": sample, "total_cells": cells,
                "conventional_mean": values[0], "conventional_std": values[1],
                "df_mean": values[2], "df_std": values[3]}
    return [row("a.mcap", "#1", "P1", 136, (0.65, 0.214, 0.78, 0.168)),
            row("a.mcap", "#1", "P2", 140, (0.08, 0.06, 0.02, 0.044)),
            row("b.mcap", "#2", "G1", 126, (0.72, 0.184, 0.71, float("nan")))]


def test_markdown_follows_the_papers_layout() -> None:
    assert to_markdown(table1_frame(_table())) == (
        "| Environment | Sample (position) | Total cells | Stepan approach: mean probability"
        " | Stepan approach: standard deviation | Proposed approach using DF: mean probability"
        " | Proposed approach using DF: standard deviation |\n"
        "|---|---|---:|---:|---:|---:|---:|\n"
        "| #1 | P1 | 136 | 0.650 | 0.214 | 0.780 | 0.168 |\n"
        "|  | P2 | 140 | 0.080 | 0.060 | 0.020 | 0.044 |\n"
        "| #2 | G1 | 126 | 0.720 | 0.184 | 0.710 | n/a |\n")


def test_an_environment_recorded_twice_names_its_recordings() -> None:
    rows = _table()
    rows[2]["environment"] = "#1"
    text = to_markdown(table1_frame(rows))
    assert "| #1 (a.mcap) | P1 |" in text
    assert "|  | P2 |" in text
    assert "| #1 (b.mcap) | G1 |" in text


def test_csv_keeps_every_column_at_full_precision() -> None:
    lines = to_csv(table1_frame(_table()[:1])).splitlines()
    assert lines == ["recording,environment,sample,added,total_cells,conventional_mean,"
                     "conventional_std,df_mean,df_std",
                     "a.mcap,#1,P1,false,136,0.65,0.214,0.78,0.168"]


def test_blocks_that_are_not_the_papers_are_marked() -> None:
    rows = _table()
    rows[2].update(environment="#5", sample="K1", added=True)
    table = table1_frame(rows)
    assert table["added"].to_list() == [False, False, True]
    text = to_markdown(table)
    assert "|  | P2 | 140 |" in text
    assert "| #5 | K1 (added) | 126 | 0.720 |" in text
    assert text.endswith("| n/a |\n\n(added): a sample block of dflog's, not one of the "
                         "paper's Table 1.\n")
    assert to_csv(table).splitlines()[3].startswith("b.mcap,#5,K1,true,126,")
    # The paper's blocks alone: no mark and no note.
    assert "added" not in to_markdown(table1_frame(_table()))


def test_load_sample_blocks_from_toml(tmp_path: Path) -> None:
    path = tmp_path / "samples.toml"
    path.write_text('[[sample]]\nname = "P1"\nrow = 8\ncol = 30\nrows = 4\ncols = 34\n'
                    'truth = "occupied"\n\n[[sample]]\nname = "P2"\nrow = 1\ncol = 2\n'
                    'rows = 3\ncols = 4\ntruth = "free"\nadded = true\n')
    assert load_sample_blocks(path) == [SampleBlock("P1", 8, 30, 4, 34, "occupied"),
                                        SampleBlock("P2", 1, 2, 3, 4, "free", added=True)]


@pytest.mark.parametrize(("text", "message"), [
    ('[[sample]]\nname = "P1"\nrow = 8\ncol = 3\nrows = 0\ncols = 3\ntruth = "free"\n',
     r"sample\[0\]\.rows: expected an integer >= 1, got 0"),
    ('[[sample]]\nname = "P1"\nrow = 8\ncol = 3\nrows = 2\ntruth = "free"\n',
     r"sample\[0\]\.cols: missing key"),
    ('[[sample]]\nname = "P1"\nrow = 1\ncol = 3\nrows = 2\ncols = 2\ntruth = "wet"\n',
     r"sample\[0\]\.truth: expected one of 'occupied', 'free'"),
    ('[[sample]]\nname = "P1"\nrow = 1\ncol = 3\nrows = 2\ncols = 2\ntruth = "free"\n'
     'added = "yes"\n', r"sample\[0\]\.added: expected true or false, got 'yes'"),
    ('title = "nothing"\n', r"sample: expected one or more \[\[sample\]\] tables"),
    ('[[sample]\n', "TOML syntax error"),
])
def test_bad_sample_files_name_the_file_and_key(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "samples.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as caught:
        load_sample_blocks(path)
    assert str(caught.value).startswith(str(path))
