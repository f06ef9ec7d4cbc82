"""Dedicated-filter tuning on small synthetic LGMs whose best filter is known by hand."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from analysis import build_maps
from analysis.filters import Band, apply_filter, load_preset
from analysis.tune import (
    Scorer,
    SearchGrid,
    TuningCase,
    folds_of,
    load_case,
    preset_toml,
    tune_filter,
    tune_with_validation,
)
from dflog.app.cli import main
from dflog.errors import ConfigError, DflogError
from dflog.recording.reader import open_recording
from dflog.recording.writer import RecordingWriter

PERFECT = 1.0 + math.log2(0.999)   # MATCH of a certain, right cell (the clamp)


def sonar_case(name: str, occupied: int, free: int) -> TuningCase:
    """Sonar says 0.65 on every wall cell and 0.35 on every free cell; no laser evidence."""
    n = occupied + free
    return TuningCase(name, np.array([0.65] * occupied + [0.35] * free), np.ones(n, bool),
                      np.full(n, 0.5), np.zeros(n, bool),
                      np.array([100] * occupied + [0] * free, np.int8))


def paper_match(occupied: int, free: int) -> float:
    """The paper preset maps 0.65 to 0.8 (band .52-.76) and leaves 0.35 alone (no band)."""
    return (occupied * (1 + math.log2(0.8)) + free * (1 + math.log2(0.65))) / (occupied + free)


def test_scorer_applies_filter_fusion_and_match() -> None:
    paper = load_preset("paper")
    case = sonar_case("a", 2, 2)
    assert Scorer("match", "bayes").score([case], paper) == pytest.approx(paper_match(2, 2))
    assert Scorer("neg_brier", "bayes").score([case], paper) == pytest.approx(
        -(0.2 ** 2 + 0.35 ** 2) / 2)
    with pytest.raises(DflogError, match="tuning metric 'iou'"):
        Scorer("iou")


def test_coordinate_descent_finds_the_perfect_sonar_filter() -> None:
    paper = load_preset("paper")
    tuned, score = tune_filter([sonar_case("a", 2, 2)], paper, "sonar", Scorer("match", "bayes"))
    assert score == pytest.approx(PERFECT)
    assert tuned.laser == paper.laser
    case = sonar_case("a", 2, 2)
    filtered = apply_filter(case.sonar_prob, tuned.sonar, case.sonar_known)
    assert filtered.tolist() == [1.0, 1.0, 0.0, 0.0]


def test_laser_tuning_moves_the_laser_bands_only() -> None:
    paper = load_preset("paper")
    # Laser 0.7 on walls (below eq. 11's .81), 0.3 on floor (above .26); no sonar evidence.
    case = TuningCase("l", np.full(4, 0.5), np.zeros(4, bool), np.array([0.7, 0.7, 0.3, 0.3]),
                      np.ones(4, bool), np.array([100, 100, 0, 0], np.int8))
    tuned, score = tune_filter([case], paper, "laser", Scorer("match", "bayes"),
                               SearchGrid(edge_step=0.05))
    assert score == pytest.approx(PERFECT)
    assert tuned.sonar == paper.sonar
    assert tuned.laser != paper.laser


def test_leave_one_out_scores_each_recording_it_did_not_tune_on() -> None:
    paper = load_preset("paper")
    counts = {"a": (2, 2), "b": (1, 3), "c": (3, 1)}
    cases = [sonar_case(name, *n) for name, n in counts.items()]
    report = tune_with_validation(cases, paper, "sonar", Scorer("match", "bayes"), name="lab")
    assert [fold.held_out for fold in report.folds] == [("a",), ("b",), ("c",)]
    for fold in report.folds:
        assert fold.tuned == pytest.approx(PERFECT)
        assert fold.base == pytest.approx(paper_match(*counts[fold.held_out[0]]))
    assert report.preset.name == "lab"
    assert report.base_score == pytest.approx(np.mean([paper_match(*n)
                                                       for n in counts.values()]))
    assert "held-out (cross-validation)" in report.summary()


def test_folds_deal_recordings_round_robin_and_refuse_impossible_counts() -> None:
    assert folds_of(5, 2) == [[0, 2, 4], [1, 3]]
    assert folds_of(3, None) == [[0], [1], [2]]
    with pytest.raises(DflogError, match=r"--folds 4: expected 2\.\.3"):
        folds_of(3, 4)
    with pytest.raises(DflogError, match="needs at least 2 recordings"):
        tune_with_validation([sonar_case("a", 1, 1)], load_preset("paper"), "sonar",
                             Scorer("match", "bayes"), folds=2)


def test_written_preset_loads_back_identically(tmp_path: Path) -> None:
    paper = load_preset("paper")
    (tmp_path / "paper.toml").write_text(preset_toml(paper))
    assert load_preset(str(tmp_path / "paper.toml")) == paper
    report = tune_with_validation([sonar_case("a", 2, 2)], paper, "sonar", Scorer("match", "bayes"),
                                  name="lab")
    path = tmp_path / "lab.toml"
    path.write_text(preset_toml(report.preset))
    loaded = load_preset(str(path))
    assert loaded == report.preset
    assert loaded.sonar[0] == Band(report.preset.sonar[0].lower, math.inf,
                                   report.preset.sonar[0].output)


def test_tune_command_on_simulated_recordings(tmp_path: Path, simulated,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    recordings = [str(simulated(environment, seed, duration=2.0))
                  for seed, environment in enumerate(("env1", "env4"), start=1)]
    out = tmp_path / "lab-laser.toml"
    status = main(["tune", *recordings, "--sensor", "laser", "--out", str(out),
                   "--edge-step", "0.1", "--output-step", "0.25"])
    assert status == 0
    tuned = load_preset(str(out))
    paper = load_preset("paper")
    assert tuned.name == "lab-laser" and tuned.sonar == paper.sonar
    report = capsys.readouterr().out
    assert f"{recordings[0]}: tuned " in report and f"{recordings[1]}: tuned " in report
    training, base = (float(v) for v in
                      re.search(r"training score (\S+) \(base preset 'paper': (\S+)\)",
                                report).groups())
    # the written preset is the one that scored: rescored on the same recordings, as printed
    cases = [load_case(path, {}, "laser") for path in recordings]
    assert Scorer().score(cases, tuned) == pytest.approx(training, abs=5e-5)
    assert Scorer().score(cases, paper) == pytest.approx(base, abs=5e-5)


def test_a_case_scores_as_the_build_scores_its_fused_map_even_without_sonar(
        tmp_path: Path, simulated) -> None:
    full = simulated("env1", 2, duration=2.0)
    laser_only = tmp_path / "laser-only.mcap"
    rec = open_recording(full)
    with RecordingWriter(laser_only, session=rec.session, rig_text=rec.rig.to_toml(),
                         blueprint=rec.blueprint) as writer:
        for topic, log_time, message in rec.messages():
            if not topic.startswith("/sonar/"):
                writer.write(topic, message, log_time)
    paper = load_preset("paper")
    for path in (full, laser_only):
        case = load_case(str(path), {}, "laser")
        # the paper preset and bayes fusion: the build's own fused map and MATCH
        assert Scorer().score([case], paper) == pytest.approx(build_maps(path).match["fused"],
                                                              abs=1e-12)
    assert not case.sonar_known.any() and (case.sonar_prob == 0.5).all()
    with pytest.raises(DflogError, match=r"laser-only\.mcap: no sonar channel: nothing to tune "
                                         "the sonar filter on"):
        load_case(str(laser_only), {}, "sonar")


def test_tune_command_refuses_impossible_folds_before_building(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    recording = tmp_path / "a.mcap"
    recording.write_bytes(b"")  # never opened: the folds are refused first
    out = tmp_path / "t.toml"
    assert main(["tune", str(recording), "--sensor", "sonar", "--out", str(out),
                 "--folds", "3"]) == 2
    error = capsys.readouterr().err
    assert error == "dflog tune: error: --folds 3: cross-validation needs at least 2 recordings\n"
    assert not out.exists()


def test_tune_command_refuses_a_bad_build_option_before_building(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    recording = tmp_path / "a.mcap"
    recording.write_bytes(b"")  # never opened
    assert main(["tune", str(recording), "--sensor", "sonar", "--out", str(tmp_path / "t.toml"),
                 "--resolution", "-1"]) == ConfigError.exit_code
    assert capsys.readouterr().err == ("dflog tune: error: build config: resolution -1.0, "
                                       "expected a positive cell size in metres\n")
