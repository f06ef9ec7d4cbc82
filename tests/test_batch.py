"""The batch runner: recordings found, failures isolated, local processes equal to one process."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from analysis.batch import (
    BatchResult,
    MetricsJob,
    RecordingResult,
    collect_recordings,
    evaluate_grids,
    run_batch,
)
from dflog.blueprint import GridFrame
from dflog.errors import DflogError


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


class _Blueprint:
    """A 0.1 m blueprint: free, one wall down column 0, nothing known in column 3."""

    def rasterise(self, resolution: float) -> SimpleNamespace:
        assert resolution == 0.1
        data = np.zeros((2, 4), np.int8)
        data[:, 0] = 100
        data[:, 3] = -1
        return SimpleNamespace(data=data, origin_x=0.0, origin_y=0.0, resolution=0.1)


def test_evaluate_grids_aligns_the_blueprint_and_scores_each_grid() -> None:
    frame = GridFrame(0.1, 0.0, 0.1, 3, 2)   # one cell right of the blueprint's origin
    perfect = np.array([[0.0, 0.0, 0.7], [0.0, 0.0, 0.7]])  # truth here: free, free, unknown
    grids = {"sonar": SimpleNamespace(prob=perfect, known=np.ones((2, 3), bool), frame=frame),
             "fused": SimpleNamespace(prob=np.full((2, 3), 0.5), known=np.zeros((2, 3), bool),
                                      frame=frame)}
    job = MetricsJob("r.mcap", grids=("sonar", "fused"))
    rows = evaluate_grids("r.mcap", "env1", grids, _Blueprint(), job, step=4)
    values = {(row["grid"], row["metric"]): row["value"] for row in rows}
    assert all(row["step"] == 4 and row["environment"] == "env1" for row in rows)
    assert values["sonar", "brier"] == 0.0
    assert values["fused", "brier"] == pytest.approx(0.25)
    assert values["fused", "unknown_fraction"] == 1.0
    assert values["sonar", "unknown_fraction"] == 0.0
    with pytest.raises(DflogError, match="no grid 'laser'"):
        evaluate_grids("r.mcap", "env1", grids, _Blueprint(), MetricsJob("r.mcap"))
