"""The batch runner: recordings found, failures isolated, local processes equal to one process."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import polars as pl
import pytest

from analysis import BuildConfig, build_maps, iter_build
from analysis.batch import (
    BatchResult,
    collect_recordings,
    evaluate_grids,
    evaluate_recording,
    run_batch,
)
from analysis.jobs import MetricsJob, RecordingResult
from analysis.lgm import LogOddsGrid
from analysis.metrics import METRIC_NAMES
from dflog.app.cli import main
from dflog.errors import ConfigError, DflogError
from dflog.recording.reader import open_recording
from dflog.recording.writer import RecordingWriter
from dflog.world.blueprint import Blueprint, GridFrame, MapGrid, blueprint_from_grid


def fake_evaluate(job: MetricsJob) -> RecordingResult:
    """A stand-in for building maps: rows derived from the name; "bad" fails, "odd" complains."""
    name = Path(job.recording).stem
    if name == "bad":
        return RecordingResult(job.recording, failure="bad: not an MCAP file")
    result = RecordingResult(job.recording, environment=f"env-{name}")
    for grid in job.grids:
        result.metrics.append({"recording": job.recording, "environment": result.environment,
                               "grid": grid, "metric": "length", "value": float(len(name))})
    result.table1.append({"recording": job.recording, "environment": result.environment,
                          "sample": "P1", "total_cells": len(name), "conventional_mean": 0.25,
                          "conventional_std": 0.5, "df_mean": 0.75, "df_std": 0.125})
    if name == "odd":
        result.problems.append("sample block P9 lies outside the grid")
    return result


def _jobs(names: list[str]) -> list[MetricsJob]:
    return [MetricsJob(f"{name}.mcap", grids=("sonar", "fused")) for name in names]


def test_failures_and_problems_are_reported_and_the_rest_goes_on() -> None:
    result = run_batch(_jobs(["a", "bad", "odd"]), evaluate=fake_evaluate, progress=False)
    assert result.problems == [("bad.mcap", "bad: not an MCAP file"),
                               ("odd.mcap", "sample block P9 lies outside the grid")]
    assert result.metrics.columns == ["recording", "environment", "grid", "metric", "value"]
    assert result.metrics.rows() == [
        ("a.mcap", "env-a", "sonar", "length", 1.0), ("a.mcap", "env-a", "fused", "length", 1.0),
        ("odd.mcap", "env-odd", "sonar", "length", 3.0),
        ("odd.mcap", "env-odd", "fused", "length", 3.0)]
    assert result.table1["recording"].to_list() == ["a.mcap", "odd.mcap"]


def _same(left: BatchResult, right: BatchResult) -> bool:
    return (left.metrics.equals(right.metrics) and left.table1.equals(right.table1)
            and left.problems == right.problems)


@pytest.mark.slow  # measured over 3 s (pytest --durations)
def test_two_spawned_workers_give_the_same_tables_in_job_order() -> None:
    jobs = _jobs(["bbb", "a", "bad", "cc", "odd"])
    alone = run_batch(jobs, workers=1, evaluate=fake_evaluate, progress=False)
    pooled = run_batch(jobs, workers=2, evaluate=fake_evaluate, progress=False)
    assert _same(alone, pooled)
    assert pooled.metrics["recording"].unique(maintain_order=True).to_list() == [
        "bbb.mcap", "a.mcap", "cc.mcap", "odd.mcap"]


def test_workers_must_be_positive() -> None:
    with pytest.raises(DflogError, match="--workers 0"):
        run_batch(_jobs(["a"]), workers=0, evaluate=fake_evaluate, progress=False)


def test_a_bad_job_option_stops_the_batch_before_any_job() -> None:
    ran = []

    def evaluate(job: MetricsJob) -> RecordingResult:
        ran.append(job)
        return fake_evaluate(job)

    jobs = [MetricsJob("a.mcap"), MetricsJob("b.mcap", build_options=(("fusion", "mean"),))]
    with pytest.raises(ConfigError, match="build config: fusion 'mean'"):
        run_batch(jobs, evaluate=evaluate, progress=False)
    with pytest.raises(ConfigError, match="standard deviation formula 'population'"):
        run_batch([MetricsJob("a.mcap", std_formula="population")], evaluate=evaluate,
                  progress=False)
    assert ran == []


def test_a_step_that_raises_stops_the_batch_between_recordings() -> None:
    ran: list[str] = []
    steps: list[int] = []

    def evaluate(job: MetricsJob) -> RecordingResult:
        ran.append(job.recording)
        return fake_evaluate(job)

    def step() -> None:  # before the first job, then after each result; the third stops it
        steps.append(len(ran))
        if len(steps) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_batch(_jobs(["a", "b", "c"]), evaluate=evaluate, progress=False, step=step)
    assert (steps, ran) == ([0, 1, 2], ["a.mcap", "b.mcap"])


def test_collect_recordings_from_files_directories_and_globs(tmp_path: Path) -> None:
    (tmp_path / "env1").mkdir()
    (tmp_path / "env2").mkdir()
    (tmp_path / "empty").mkdir()
    for name in ("env1/a.mcap", "env1/b.mcap", "env2/c.mcap", "env2/notes.txt"):
        (tmp_path / name).write_bytes(b"")
    found, problems = collect_recordings([
        str(tmp_path / "env2" / "c.mcap"), str(tmp_path / "env1"), str(tmp_path / "*" / "*.mcap"),
        str(tmp_path / "nothing-*.mcap"), str(tmp_path / "empty"), str(tmp_path / "gone.mcap")])
    assert found == [str(tmp_path / name) for name in ("env2/c.mcap", "env1/a.mcap",
                                                        "env1/b.mcap")]
    assert [message for _, message in problems] == [
        f"no recording matches {str(tmp_path / 'nothing-*.mcap')!r}",
        f"directory {tmp_path / 'empty'} holds no .mcap recording",
        f"{tmp_path / 'gone.mcap'}: no such file or directory"]
    with pytest.raises(DflogError) as nothing:
        collect_recordings([str(tmp_path / "nothing-*.mcap"), str(tmp_path / "empty")])
    assert str(nothing.value) == (
        f"no recording found (no recording matches {str(tmp_path / 'nothing-*.mcap')!r}; "
        f"directory {tmp_path / 'empty'} holds no .mcap recording): expected .mcap files, "
        "directories holding them, or globs matching them")


@pytest.mark.parametrize(("inputs", "extra", "error", "message"), [
    ("runs-*.mcap", [], DflogError,
     "dflog metrics: error: no recording found (no recording matches "),
    ("runs-*.mcap", ["--cluster", "127.0.0.1:8786"], DflogError,
     "dflog metrics: error: --cluster '127.0.0.1:8786': expected a scheduler address "
     "tcp://HOST:PORT"),
    # the same for every recording: refused once, before any is opened (a.mcap is no MCAP)
    ("a.mcap", ["--resolution", "0"], ConfigError,
     "dflog metrics: error: build config: resolution 0.0, expected a positive cell size in "
     "metres"),
    ("a.mcap", ["--filter-preset", "nope"], ConfigError,
     "dflog metrics: error: filter preset 'nope': unknown, expected one of"),
])
def test_metrics_command_refuses_bad_input_in_one_line(tmp_path: Path, inputs: str,
                                                       extra: list[str], error: type,
                                                       message: str,
                                                       capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "a.mcap").write_bytes(b"")
    out = tmp_path / "t.md"
    assert main(["metrics", str(tmp_path / inputs), "--out", str(out), "--workers", "1",
                 *extra]) == error.exit_code
    printed = capsys.readouterr().err
    assert printed.startswith(message) and printed.count("\n") == 1
    assert not out.exists()


def _small_blueprint() -> Blueprint:
    """A 0.1 m blueprint from the origin: free, a wall down column 0, column 3 unknown."""
    data = np.zeros((2, 4), np.int8)
    data[:, 0] = 100
    data[:, 3] = -1
    return blueprint_from_grid(MapGrid(data, 0.1, 0.0, 0.0), "small")


def test_evaluate_grids_aligns_the_blueprint_and_scores_each_grid() -> None:
    frame = GridFrame(0.1, 0.0, 0.1, 3, 2)   # one cell right of the blueprint's origin
    perfect = np.array([[0.0, 0.0, 0.7], [0.0, 0.0, 0.7]])  # truth here: free, free, unknown
    grids = {"sonar": SimpleNamespace(prob=perfect, known=np.ones((2, 3), bool), frame=frame),
             "fused": SimpleNamespace(prob=np.full((2, 3), 0.5), known=np.zeros((2, 3), bool),
                                      frame=frame)}
    job = MetricsJob("r.mcap", grids=("sonar", "fused"))
    rows = evaluate_grids("r.mcap", "env1", grids, _small_blueprint(), job, step=4)
    values = {(row["grid"], row["metric"]): row["value"] for row in rows}
    assert all(row["step"] == 4 and row["environment"] == "env1" for row in rows)
    assert values["sonar", "brier"] == 0.0
    assert values["fused", "brier"] == pytest.approx(0.25)
    assert values["fused", "unknown_fraction"] == 1.0
    assert values["sonar", "unknown_fraction"] == 0.0
    with pytest.raises(DflogError, match="no grid 'laser'"):
        evaluate_grids("r.mcap", "env1", grids, _small_blueprint(), MetricsJob("r.mcap"))


@pytest.fixture(scope="module")
def env1_recording(simulated) -> Path:
    return simulated("env1", 3, duration=2.0)


def test_metrics_command_writes_both_tables_to_markdown(env1_recording: Path,
                                                        tmp_path: Path) -> None:
    out = tmp_path / "t.md"
    status = main(["metrics", str(env1_recording.parent), "--out", str(out), "--workers", "1",
                   "--no-progress", "--grids", "fused", "conventional"])
    assert status == 0
    text = out.read_text()
    assert text.startswith("# Table 1\n")
    # env1's blueprint blocks, on a grid of the blueprint's own frame: the same cell counts.
    for sample, cells in (("P1", 136), ("P2", 140), ("P3", 88), ("P4", 110)):
        assert f"| {sample} | {cells} |" in text
    assert "# Blueprint metrics" in text and "| match_bits |" in text


def test_metrics_command_tidy_parquet_with_table1_beside(env1_recording: Path,
                                                         tmp_path: Path) -> None:
    out = tmp_path / "m.parquet"
    samples = tmp_path / "samples.toml"
    samples.write_text('[[sample]]\nname = "S1"\nrow = 60\ncol = 70\nrows = 3\ncols = 4\n'
                       'truth = "free"\n')
    # (a block outside the grid is refused before any build: tests/test_cli_inputs.py)
    status = main(["metrics", str(env1_recording), "--out", str(out), "--workers", "1",
                   "--no-progress", "--grids", "laser", "--samples", str(samples)])
    assert status == 0
    metrics = pl.read_parquet(out)
    assert metrics.columns == ["recording", "environment", "grid", "metric", "value"]
    assert metrics["metric"].to_list() == list(METRIC_NAMES)
    assert set(metrics["environment"]) == {"env1"}
    table = pl.read_csv(tmp_path / "m.table1.csv")
    assert table["sample"].to_list() == ["S1"] and table["total_cells"].to_list() == [12]
    assert "| env1 | S1 | 12 |" in (tmp_path / "m.table1.md").read_text()


def test_a_laser_only_recording_scores_the_grids_it_has(env1_recording: Path,
                                                        tmp_path: Path) -> None:
    laser_only = tmp_path / "laser-only.mcap"
    rec = open_recording(env1_recording)
    with RecordingWriter(laser_only, session=rec.session, rig_text=rec.rig.to_toml(),
                         blueprint=rec.blueprint) as writer:
        for topic, log_time, message in rec.messages():
            if not topic.startswith("/sonar/"):
                writer.write(topic, message, log_time)
    result = evaluate_recording(MetricsJob(str(laser_only)))
    assert result.failure is None
    assert result.problems == ["grid sonar not built (no sonar channel)",
                               "grid df_sonar not built (no sonar channel)"]
    scored = {row["grid"] for row in result.metrics}
    assert scored == {"laser", "conventional", "df_laser", "fused", "common_threshold",
                      "laser_confirmed"}
    match = {row["grid"]: row["value"] for row in result.metrics if row["metric"] == "match_bits"}
    # the default baseline is common-threshold: its grid is the conventional one
    assert match.pop("common_threshold") == match["conventional"]
    del match["laser_confirmed"]
    assert match == pytest.approx(build_maps(laser_only).match, abs=1e-12)
    assert [row["sample"] for row in result.table1] == ["P1", "P2", "P3", "P4"]


def test_a_blueprint_that_does_not_fit_the_grid_fails_before_the_build(
        env1_recording: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def no_reading(*args: object) -> None:
        raise AssertionError("a reading was mapped")

    monkeypatch.setattr(LogOddsGrid, "update_scan", no_reading)
    monkeypatch.setattr(LogOddsGrid, "update_cone", no_reading)
    result = evaluate_recording(MetricsJob(str(env1_recording),
                                           build_options=(("resolution", 0.6),)))
    assert result.failure == ("blueprint resolution 0.05 m and grid resolution 0.6 m differ by a "
                              "factor 12: expected at most 8 (is one of them in the wrong unit?)")


def test_per_step_rows_follow_the_snapshots_and_end_with_the_final_scores(
        env1_recording: Path) -> None:
    options = (("snapshot", 0.5),)
    steps = [snapshot.step for snapshot in iter_build(env1_recording, BuildConfig(snapshot=0.5))]
    per_step = evaluate_recording(MetricsJob(str(env1_recording), grids=("fused",),
                                             per_step=True, build_options=options))
    final = evaluate_recording(MetricsJob(str(env1_recording), grids=("fused",)))
    assert len(steps) >= 3
    assert [row["step"] for row in per_step.metrics] == [s for s in steps
                                                         for _ in METRIC_NAMES]
    last = [{k: v for k, v in row.items() if k != "step"}
            for row in per_step.metrics[-len(METRIC_NAMES):]]
    assert last == final.metrics
    assert per_step.table1 == final.table1


def test_metrics_command_builds_with_the_filter_preset_and_fusion_asked_for(
        env1_recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "m.csv"
    assert main(["metrics", str(env1_recording), "--out", str(out), "--workers", "1",
                 "--no-progress", "--grids", "fused", "--filter-preset", "paper-as-printed",
                 "--fusion", "max"]) == 0
    metrics = pl.read_csv(out).filter(pl.col("metric") == "match_bits")
    config = BuildConfig(filter_preset="paper-as-printed", fusion="max")
    expected = build_maps(env1_recording, config).match["fused"]
    assert metrics["value"].to_list() == [pytest.approx(expected, abs=1e-12)]
    assert expected != pytest.approx(build_maps(env1_recording).match["fused"], abs=1e-6)


def test_metrics_command_refuses_an_unwritable_output_before_the_batch(
        env1_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    blocker = tmp_path / "results"
    blocker.write_text("a file where the folder should be")
    assert main(["metrics", str(env1_recording), "--out", str(blocker / "t.md"), "--workers", "1",
                 "--no-progress"]) == 2
    error = capsys.readouterr().err
    assert error == (f"dflog metrics: error: {blocker / 't.md'}: the output's folder "
                     f"{blocker} is not a folder\n")
    assert error.count("\n") == 1
    (tmp_path / "t.md").mkdir()
    assert main(["metrics", str(env1_recording), "--out", str(tmp_path / "t.md")]) == 2
    assert capsys.readouterr().err.endswith("t.md: a directory, expected a file to write\n")
