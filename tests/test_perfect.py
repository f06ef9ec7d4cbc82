"""The ceilings docs/metrics.md gives for the shipped rooms are what the code computes."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from analysis.perfect import ceiling_table, perfect_scores

REPO = Path(__file__).resolve().parents[1]
ROOMS = {f"env{n}": REPO / "recordings" / f"env{n}" / f"env{n}.mcap" for n in range(1, 7)}


@pytest.mark.slow
def test_the_documented_ceilings_are_the_computed_ones() -> None:
    text = (REPO / "docs" / "metrics.md").read_text(encoding="utf-8")
    documented = re.search(r"<!-- ceiling table: begin -->\n(.*?)\n<!-- ceiling table: end -->",
                           text, re.S)
    assert documented is not None, "docs/metrics.md has lost its ceiling table"
    assert documented.group(1) == ceiling_table(ROOMS)


def test_a_perfect_map_is_perfect_and_an_ideal_observer_is_not_by_exact_cells() -> None:
    scores = perfect_scores(ROOMS["env1"])
    assert scores["blueprint"]["F1 drawn"] == 1.0 and scores["blueprint"]["boundary F k=0"] == 1.0
    observed = scores["observed"]
    assert observed["boundary F k=0"] == 1.0 and observed["F1 faces"] == 1.0
    # Only a wall's face can be seen: the exact-cell F1 of what the rig could observe is far
    # from 1 when the blueprint draws walls four cells thick.
    assert observed["F1 drawn"] < 0.5
