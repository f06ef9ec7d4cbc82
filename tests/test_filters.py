"""Dedicated filters (eq. 10, 11) as data: both presets at every band edge, user and bad presets."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from analysis.filters import Band, apply_filter, load_preset, preset_names
from dflog.errors import ConfigError, DflogError

TINY = 1e-9

# Sonar, eq. 10: (probability, paper, paper-as-printed). Bands in order: P > .76 -> 1.0 (0.1 as
# printed), .52 < P < .76 -> 0.8, .45 < P < .54 -> 0.5, 0 < P < .26 -> 0, otherwise unchanged.
SONAR_CASES = [
    (0.0, 0.0, 0.0),                       # 0 < P fails: unchanged (0)
    (TINY, 0.0, 0.0),
    (0.26 - TINY, 0.0, 0.0),
    (0.26, 0.26, 0.26),                    # open interval: unchanged
    (0.26 + TINY, 0.26 + TINY, 0.26 + TINY),
    (0.45 - TINY, 0.45 - TINY, 0.45 - TINY),
    (0.45, 0.45, 0.45),
    (0.45 + TINY, 0.5, 0.5),
    (0.5, 0.5, 0.5),
    (0.52 - TINY, 0.5, 0.5),
    (0.52, 0.5, 0.5),                      # not in (.52, .76) but in (.45, .54)
    (0.52 + TINY, 0.8, 0.8),               # overlap: the first band wins
    (0.53, 0.8, 0.8),
    (0.54 - TINY, 0.8, 0.8),
    (0.54, 0.8, 0.8),
    (0.54 + TINY, 0.8, 0.8),
    (0.76 - TINY, 0.8, 0.8),
    (0.76, 0.76, 0.76),                    # neither > .76 nor < .76: unchanged
    (0.76 + TINY, 1.0, 0.1),
    (0.81, 1.0, 0.1),
    (1.0, 1.0, 0.1),
]

# Laser, eq. 11 (the same in both presets): P > .81 -> 1, 0 < P < .26 -> 0, otherwise unchanged.
LASER_CASES = [
    (0.0, 0.0), (TINY, 0.0), (0.26 - TINY, 0.0), (0.26, 0.26), (0.26 + TINY, 0.26 + TINY),
    (0.45, 0.45), (0.52, 0.52), (0.54, 0.54), (0.76, 0.76), (0.81 - TINY, 0.81 - TINY),
    (0.81, 0.81), (0.81 + TINY, 1.0), (1.0, 1.0),
]


def test_shipped_presets() -> None:
    assert {"paper", "paper-as-printed"} <= set(preset_names())
    paper = load_preset("paper")
    assert paper.name == "paper"
    assert paper.sonar[0] == Band(0.76, math.inf, 1.0)
    assert load_preset("paper-as-printed").sonar[0] == Band(0.76, math.inf, 0.1)


@pytest.mark.parametrize("preset", ["paper", "paper-as-printed"])
def test_sonar_filter_at_every_band_edge(preset: str) -> None:
    column = 1 if preset == "paper" else 2
    prob = np.array([case[0] for case in SONAR_CASES])
    expected = np.array([case[column] for case in SONAR_CASES])
    out = apply_filter(prob, load_preset(preset).sonar)
    np.testing.assert_array_equal(out, expected)


@pytest.mark.parametrize("preset", ["paper", "paper-as-printed"])
def test_laser_filter_at_every_band_edge(preset: str) -> None:
    prob = np.array([case[0] for case in LASER_CASES])
    out = apply_filter(prob, load_preset(preset).laser)
    np.testing.assert_array_equal(out, np.array([case[1] for case in LASER_CASES]))


def test_unknown_cells_are_untouched_and_input_is_not_modified() -> None:
    prob = np.array([[0.9, 0.1], [0.6, 0.5]])
    known = np.array([[True, False], [False, True]])
    out = apply_filter(prob, load_preset("paper").sonar, known)
    np.testing.assert_array_equal(out, [[1.0, 0.1], [0.6, 0.5]])
    np.testing.assert_array_equal(prob, [[0.9, 0.1], [0.6, 0.5]])


def test_a_user_preset_file_loads_and_applies(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text('description = "strict"\n'
                    "[[sonar]]\nlower = 0.9\noutput = 1\n"
                    "[[sonar]]\nupper = 0.2\noutput = 0\n"
                    "[[laser]]\nlower = 0.5\nupper = 0.7\noutput = 0.6\n")
    preset = load_preset(str(path))
    assert preset.name == "mine"
    assert preset.sonar == (Band(0.9, math.inf, 1.0), Band(-math.inf, 0.2, 0.0))
    np.testing.assert_array_equal(apply_filter(np.array([0.95, 0.9, 0.1, 0.5]), preset.sonar),
                                  [1.0, 0.9, 0.0, 0.5])
    np.testing.assert_array_equal(apply_filter(np.array([0.55, 0.7]), preset.laser), [0.6, 0.7])


@pytest.mark.parametrize(("body", "message"), [
    ("[[sonar]]\nlower = 0.7\nupper = 0.5\noutput = 1\n", r"sonar\[0\]\.upper.*lower < upper"),
    ("[[laser]]\nlower = 0.1\nupper = 0.2\noutput = 0\n[[laser]]\nlower = 0.8\noutput = 1.5\n",
     r"laser\[1\]\.output.*\[0, 1\]"),
    ("[[sonar]]\nlower = 0.7\nouptut = 1\n", r"sonar\[0\]: unknown key 'ouptut'"),
    ("sonar_bands = []\n", r"unknown key 'sonar_bands'"),
    ("[[sonar]]\nlower = 0.7\n", r"sonar\[0\]: missing key 'output'"),
    ("[[sonar]]\nlower = 'high'\noutput = 1\n", r"sonar\[0\]\.lower: 'high', expected a number"),
    ("sonar = 3\n", r"key 'sonar' must be an array of tables"),
    ("[[sonar]\n", r"not a readable TOML"),
])
def test_bad_preset_names_file_and_key(tmp_path: Path, body: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(ConfigError, match=message) as error:
        load_preset(str(path))
    assert str(path) in str(error.value)


def test_missing_preset_and_file() -> None:
    with pytest.raises(ConfigError, match=r"unknown, expected one of.*paper"):
        load_preset("papper")
    with pytest.raises(ConfigError, match="not found"):
        load_preset("no/such/preset.toml")
    with pytest.raises(DflogError, match="does not match"):
        apply_filter(np.zeros((2, 2)), (), np.zeros(3, bool))
