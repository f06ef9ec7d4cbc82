"""A declared experiment (``dflog study SPEC.toml --out DIR``): configurations x recordings x
metrics, with per-configuration means and paired statistics with rooms as the unit. The spec is
``analysis.study_spec``; study.md is laid out by ``analysis.study_report``.

Every input is checked before any build (``load_spec``, ``check_recordings``).

Configurations that differ only in what happens after the LGMs (``POST_LGM_KEYS``: filters,
fusion, baselines, trust) share one build per recording: the LGMs are built once and each
configuration's grid is derived from them (``MapBuild.grids(config=...)``), which gives the same
grids as building it alone. Jobs run through the batch engine (``analysis.batch.run_jobs``:
local processes or a Dask cluster), one per (recording, LGM group).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import polars as pl

from analysis.align import blueprint_on, map_block
from analysis.batch import (
    MetricsJob,
    RecordingResult,
    Step,
    collect_recordings,
    evaluate_grids,
    no_step,
    record_failure,
    run_jobs,
)
from analysis.jobs import open_scored
from analysis.match import match_bits
from analysis.metrics import (
    BOUNDARY_TOLERANCES,
    MetricOptions,
    brier_score,
    clamped_scores,
    metric_sense,
    occupancy_confusion,
)
from analysis.observable import faces_only, observable, plan_views
from analysis.outputs import ProbabilityGrid
from analysis.rebuild import BuildConfig, iter_build
from analysis.stats import ClusteredDifference, clustered_difference, holm, verdict
from analysis.study_spec import (
    DEFAULT_METRICS,
    POST_LGM_KEYS,
    Configuration,
    Evaluation,
    Options,
    StudySpec,
)
from dflog.errors import DflogError

# -- the jobs ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class StudyJob(MetricsJob):
    """One recording, one build of its LGMs, every configuration of ``variants`` derived from it:
    (configuration name, grid, BuildConfig options)."""

    variants: tuple[Configuration, ...] = ()
    metric_names: tuple[str, ...] = DEFAULT_METRICS
    keep_grids: bool = False       # return the judged grids (for the figures)
    evaluation: Evaluation = field(default_factory=Evaluation)


@dataclass
class StudyResult(RecordingResult):
    """A recording's rows: tidy metric rows with a ``configuration`` column, sample-block means,
    and the judged grids when asked (configuration -> grid)."""

    blocks: list[dict[str, object]] = field(default_factory=list)
    sensitivity: list[dict[str, object]] = field(default_factory=list)
    grids: dict[str, ProbabilityGrid] = field(default_factory=dict)
    truth: np.ndarray | None = None
    seed: str = ""


def lgm_key(options: Options) -> Options:
    """The options that shape the LGMs (every key but ``POST_LGM_KEYS``)."""
    return tuple((k, v) for k, v in options if k not in POST_LGM_KEYS)


def plan_jobs(spec: StudySpec, recordings: Sequence[str],
              figure_recordings: Sequence[str] = ()) -> list[StudyJob]:
    """One job per (recording, group of configurations sharing their LGMs), in recording order
    then first-configuration order."""
    groups: dict[Options, list[Configuration]] = {}
    for configuration in spec.configurations:
        groups.setdefault(lgm_key(configuration.options), []).append(configuration)
    options = MetricOptions(clamp=spec.evaluation.clamp)
    return [StudyJob(recording, grids=(), build_options=variants[0].options,
                     variants=tuple(variants), metric_names=spec.metrics,
                     keep_grids=recording in figure_recordings, options=options,
                     evaluation=spec.evaluation)
            for recording in recordings for variants in groups.values()]


def evaluate_study(job: StudyJob) -> StudyResult:
    """Build one recording's LGMs once and score every configuration's grid; never raises."""
    result = StudyResult(recording=job.recording)
    record_failure(_evaluate_into, job, result)
    return result


def _evaluate_into(job: StudyJob, result: StudyResult) -> None:
    recording, blueprint, result.environment = open_scored(job.recording)
    result.seed = recording.session.get("seed", "")
    build = iter_build(recording, BuildConfig(**dict(job.build_options)))
    drawn = blueprint_on(blueprint, build.frame)
    faces = observable(drawn, build.frame, plan_views(build.plan)).faces
    truths = {"drawn": drawn, "faces": faces_only(drawn, faces)}
    truth = truths[job.evaluation.walls]
    for _ in build:  # to the end: the LGMs then hold every reading
        pass
    for variant in job.variants:
        grids = build.grids((variant.grid,), BuildConfig(**dict(variant.options)))
        if variant.grid not in grids:
            raise DflogError(f"{job.recording}: configuration {variant.name!r} judges grid "
                             f"{variant.grid!r}, which this recording cannot give "
                             f"({build.report.skipped.get(variant.grid, 'not built')})")
        grid = grids[variant.grid]
        scored = replace(job, grids=(variant.grid,))
        swept = sensitivity_rows(grid.prob, truths, job.evaluation)
        for row in evaluate_grids(job.recording, result.environment, grids, blueprint, scored,
                                  truth_by_frame={build.frame: truth}, faces=faces):
            if row["metric"] in job.metric_names:
                result.metrics.append({**row, "configuration": variant.name})
            if str(row["metric"]).startswith("boundary_f_k"):  # the tolerance sweep
                swept.append({"walls": "-", "clamp": "-", "metric": row["metric"],
                              "value": row["value"]})
        result.sensitivity += [
            {"configuration": variant.name, "recording": job.recording,
             "environment": result.environment, **row} for row in swept]
        for block in blueprint.samples:
            row0, col0, rows, cols = map_block(block.name, block.row, block.col, block.rows,
                                               block.cols, blueprint.frame, grid.frame)
            values = grid.prob[row0:row0 + rows, col0:col0 + cols]
            result.blocks.append({"configuration": variant.name, "recording": job.recording,
                                  "environment": result.environment, "sample": block.name,
                                  "truth": block.truth, "added": block.added,
                                  "cells": int(values.size),
                                  "mean": float(values.mean())})
        if job.keep_grids:
            result.grids[variant.name] = grid
    if job.keep_grids:
        result.truth = truth


def sensitivity_rows(prob: np.ndarray, truths: dict[str, np.ndarray],
                     evaluation: Evaluation) -> list[dict[str, object]]:
    """The scores a convention changes, under every convention of the sweep: exact-cell F1 and
    IoU per wall convention, MATCH and Brier per wall convention raw and through each clamp.
    (The boundary score's tolerance needs no row here: every k is a metric of its own.)"""
    rows: list[dict[str, object]] = []
    for walls in evaluation.sweep_walls:
        truth = truths[walls]
        confusion = occupancy_confusion(prob, truth)
        scores = {("raw", "f1"): confusion["f1"], ("raw", "iou"): confusion["iou"],
                  ("raw", "match_bits"): match_bits(prob, truth),
                  ("raw", "brier"): brier_score(prob, truth)}
        for bounds in evaluation.sweep_clamps:
            clamped = clamped_scores(prob, truth, bounds)
            scores[(clamp_label(bounds), "match_bits")] = clamped["match_bits_clamped"]
            scores[(clamp_label(bounds), "brier")] = clamped["brier_clamped"]
        rows += [{"walls": walls, "clamp": clamp, "metric": metric, "value": value}
                 for (clamp, metric), value in scores.items()]
    return rows


def clamp_label(bounds: tuple[float, float]) -> str:
    """A clamp as the tables name it: ``0.02-0.98``."""
    return f"{bounds[0]:g}-{bounds[1]:g}"


# -- the results -------------------------------------------------------------------------------

RESULT_SCHEMA = {"configuration": pl.String, "grid": pl.String, "recording": pl.String,
                 "environment": pl.String, "seed": pl.String, "metric": pl.String,
                 "value": pl.Float64}
BLOCK_SCHEMA = {"configuration": pl.String, "recording": pl.String, "environment": pl.String,
                "sample": pl.String, "truth": pl.String, "added": pl.Boolean, "cells": pl.Int64,
                "mean": pl.Float64}
SENSITIVITY_SCHEMA = {"configuration": pl.String, "recording": pl.String,
                      "environment": pl.String, "walls": pl.String, "clamp": pl.String,
                      "metric": pl.String, "value": pl.Float64}
PAIR_SCHEMA = {"a": pl.String, "b": pl.String, "metric": pl.String, "primary": pl.Boolean,
               "n_recordings": pl.Int64, "n_rooms": pl.Int64, "missing": pl.Int64,
               "mean": pl.Float64, "low": pl.Float64, "high": pl.Float64,
               "recording_mean": pl.Float64, "recording_low": pl.Float64,
               "recording_high": pl.Float64, "p_value": pl.Float64, "p_adjusted": pl.Float64,
               "margin": pl.Float64, "tost_p": pl.Float64, "tost_adjusted": pl.Float64,
               "room_a_wins": pl.Int64, "room_b_wins": pl.Int64, "room_ties": pl.Int64,
               "a_wins": pl.Int64, "b_wins": pl.Int64, "ties": pl.Int64, "verdict": pl.String}
CONVENTION_SCHEMA = {"a": pl.String, "b": pl.String, "family": pl.String,
                     "convention": pl.String, "metric": pl.String, "mean": pl.Float64,
                     "low": pl.Float64, "high": pl.Float64, "verdict": pl.String}
# The metric whose margin a swept score borrows: a convention changes how a quantity is
# scored, not what a tie of it means.
_SWEPT_MARGIN = {"f1": "f1", "iou": "iou", "match_bits": "match_bits_clamped",
                 "brier": "brier_clamped"}


@dataclass
class StudyOutcome:
    """Everything a study measured: ``results`` one row per configuration x recording x metric
    (in spec order), sample-block means, per-configuration summaries, paired comparisons (rooms
    as the unit), the scores under every swept convention and the verdicts under each, the
    grids kept for figures (recording -> configuration -> grid, with the blueprint raster) and
    the recordings that failed."""

    spec: StudySpec
    recordings: list[str]
    results: pl.DataFrame
    blocks: pl.DataFrame
    summary: pl.DataFrame
    pairs: pl.DataFrame
    grids: dict[str, tuple[dict[str, ProbabilityGrid], np.ndarray]]
    failures: list[tuple[str, str]]
    sensitivity: pl.DataFrame = field(
        default_factory=lambda: pl.DataFrame(schema=SENSITIVITY_SCHEMA))
    conventions: pl.DataFrame = field(
        default_factory=lambda: pl.DataFrame(schema=CONVENTION_SCHEMA))


def run_study(spec: StudySpec, recordings: Sequence[str], workers: int = 1,
              cluster: str | None = None, progress: bool = True,
              figure_recordings: Sequence[str] = (),
              in_process: bool | None = None, step: Step = no_step) -> StudyOutcome:
    """Run every job of the study and compute its statistics (``in_process`` and ``step`` as
    for ``analysis.batch.run_batch``)."""
    jobs = plan_jobs(spec, recordings, figure_recordings)
    results = run_jobs(jobs, workers=workers, cluster=cluster, evaluate=evaluate_study,
                       progress=progress, in_process=in_process, step=step)
    return summarise(spec, list(recordings), results)


def study_recordings(spec: StudySpec) -> tuple[list[str], list[tuple[str, str]]]:
    """The spec's recording files (not its rooms, which the command simulates)."""
    if not spec.files:
        return [], []
    return collect_recordings(spec.files)


def check_recordings(spec: StudySpec, files: Sequence[str]) -> None:
    """Refuse the study before anything is simulated, built or written when one of its
    recording files cannot be scored: unreadable, cut or corrupt, without a blueprint, or one
    the first configuration cannot plan (no range channel, no poses). A study is a declared
    experiment, so a bad input is a mistake in the declaration, not a recording to leave out
    (DflogError naming the file)."""
    from analysis.rebuild.plan import plan_build

    options = dict(spec.configurations[0].options)
    for path in files:
        recording, _, _ = open_scored(path)
        plan_build(recording, BuildConfig(**options))


def summarise(spec: StudySpec, recordings: list[str],
              results: Sequence[RecordingResult]) -> StudyOutcome:
    """The tables of a study from its job results."""
    failures = [(r.recording, r.failure) for r in results if r.failure is not None]
    failed = {recording for recording, _ in failures}
    metric_rows, block_rows, sensitivity_rows_ = [], [], []
    grids: dict[str, tuple[dict[str, ProbabilityGrid], np.ndarray]] = {}
    for result in results:
        if result.failure is not None or result.recording in failed:
            continue  # a recording counts whole or not at all, so every pair stays paired
        assert isinstance(result, StudyResult)
        for row in result.metrics:
            metric_rows.append({**{k: row[k] for k in RESULT_SCHEMA if k in row},
                                "seed": result.seed})
        block_rows += result.blocks
        sensitivity_rows_ += result.sensitivity
        if result.grids and result.truth is not None:
            kept, _ = grids.setdefault(result.recording, ({}, result.truth))
            kept.update(result.grids)
    order = {c.name: i for i, c in enumerate(spec.configurations)}
    metric_order = {m: i for i, m in enumerate(spec.metrics)}
    rec_order = {r: i for i, r in enumerate(recordings)}
    table = pl.DataFrame(metric_rows, schema=RESULT_SCHEMA, orient="row")
    table = table.with_columns(
        pl.col("configuration").replace_strict(order, return_dtype=pl.Int64).alias("_c"),
        pl.col("recording").replace_strict(rec_order, return_dtype=pl.Int64).alias("_r"),
        pl.col("metric").replace_strict(metric_order, return_dtype=pl.Int64).alias("_m"),
    ).sort("_c", "_r", "_m").drop("_c", "_r", "_m") if table.height else table
    blocks = pl.DataFrame(block_rows, schema=BLOCK_SCHEMA, orient="row")
    sensitivity = pl.DataFrame(sensitivity_rows_, schema=SENSITIVITY_SCHEMA, orient="row")
    summary = table.group_by("configuration", "metric", maintain_order=True).agg(
        pl.col("value").count().alias("n"), pl.col("value").mean().alias("mean"),
        pl.col("value").std().alias("sd"))
    return StudyOutcome(spec, [r for r in recordings if r not in failed], table, blocks, summary,
                        paired_table(spec, table), grids, failures, sensitivity,
                        convention_table(spec, sensitivity))


def _compare(spec: StudySpec, part: pl.DataFrame, a: str, b: str, metric: str,
             margin_metric: str) -> ClusteredDifference:
    """The room-clustered difference a - b of ``metric`` in ``part`` (rows of one metric and
    convention: configuration, recording, environment, value)."""
    values = {name: {r: (e, v) for r, e, v in part.filter(pl.col("configuration") == name)
                     .select("recording", "environment", "value").iter_rows()}
              for name in (a, b)}
    common = [r for r in values[a] if r in values[b]]
    return clustered_difference(
        np.array([values[a][r][1] for r in common], np.float64),
        np.array([values[b][r][1] for r in common], np.float64),
        [values[a][r][0] for r in common], metric_sense().get(margin_metric, 0),
        spec.evaluation.margin(margin_metric), spec.resamples, spec.seed,
        alpha=spec.evaluation.alpha)


def paired_table(spec: StudySpec, table: pl.DataFrame) -> pl.DataFrame:
    """Per pair and metric: the room-clustered difference a - b (``analysis.stats``), its
    p-value Holm-adjusted over the exploratory comparisons (every pair not declared primary,
    times every metric; primary pairs are tested as declared, unadjusted) and its verdict."""
    rows = []
    for a, b in spec.pairs:
        for metric in spec.metrics:
            diff = _compare(spec, table.filter(pl.col("metric") == metric), a, b, metric, metric)
            rows.append({"a": a, "b": b, "metric": metric, "primary": (a, b) in spec.primary,
                         "diff": diff})
    exploratory = [i for i, row in enumerate(rows) if not row["primary"]]
    adjusted = {i: row["diff"].p_value for i, row in enumerate(rows)}
    tost = {i: row["diff"].tost_p for i, row in enumerate(rows)}
    if exploratory:
        adjusted.update(zip(exploratory, holm([adjusted[i] for i in exploratory]), strict=True))
        tost.update(zip(exploratory, holm([tost[i] for i in exploratory]), strict=True))
    out = []
    for i, row in enumerate(rows):
        diff = row.pop("diff")
        fields = {k: v for k, v in dataclasses.asdict(diff).items() if k in PAIR_SCHEMA}
        out.append({**row, **fields, "p_adjusted": adjusted[i], "tost_adjusted": tost[i],
                    "verdict": verdict(diff, float(adjusted[i]), spec.evaluation.alpha,
                                       float(tost[i]))})
    return pl.DataFrame(out, schema=PAIR_SCHEMA, orient="row")


def conventions(evaluation: Evaluation) -> list[tuple[str, str, str, str, str]]:
    """The swept conventions: (family, label, metric as stored, walls, clamp) for every score
    a convention changes; "geometry" judges where the walls are, "calibration" the
    probabilities."""
    swept = [("geometry", f"boundary F, k = {k}", f"boundary_f_k{k}", "-", "-")
             for k in BOUNDARY_TOLERANCES]
    swept += [("geometry", f"exact-cell F1, walls {walls}", "f1", walls, "raw")
              for walls in evaluation.sweep_walls]
    for metric, name in (("match_bits", "MATCH"), ("brier", "Brier")):
        for walls in evaluation.sweep_walls:
            swept.append(("calibration", f"{name}, walls {walls}, raw", metric, walls, "raw"))
            swept += [("calibration", f"{name}, walls {walls}, clamp {clamp_label(c)}", metric,
                       walls, clamp_label(c)) for c in evaluation.sweep_clamps]
    return swept


def convention_table(spec: StudySpec, sensitivity: pl.DataFrame) -> pl.DataFrame:
    """Per pair (the primary ones, else every pair) and swept convention: the room-clustered
    difference and its verdict at the unadjusted p (a sensitivity analysis of the declared
    comparisons, not new tests)."""
    rows = []
    if sensitivity.height == 0:
        return pl.DataFrame(schema=CONVENTION_SCHEMA)
    for a, b in spec.primary or spec.pairs:
        for family, label, metric, walls, clamp in conventions(spec.evaluation):
            part = sensitivity.filter((pl.col("metric") == metric) & (pl.col("walls") == walls)
                                      & (pl.col("clamp") == clamp))
            margin_metric = _SWEPT_MARGIN.get(metric, metric)
            diff = _compare(spec, part, a, b, metric, margin_metric)
            rows.append({"a": a, "b": b, "family": family, "convention": label,
                         "metric": metric, "mean": diff.mean, "low": diff.low,
                         "high": diff.high,
                         "verdict": verdict(diff, diff.p_value, spec.evaluation.alpha)})
    return pl.DataFrame(rows, schema=CONVENTION_SCHEMA, orient="row")


def write_tables(outcome: StudyOutcome, out: Path) -> list[Path]:
    """results.parquet, results.csv (one row per configuration x recording x metric),
    blocks.csv, summary.csv, pairs.csv, sensitivity.parquet (every swept score) and
    conventions.csv (the verdicts under each convention) in ``out``."""
    files = [out / "results.parquet", out / "results.csv", out / "blocks.csv",
             out / "summary.csv", out / "pairs.csv", out / "sensitivity.parquet",
             out / "conventions.csv"]
    try:
        outcome.results.write_parquet(files[0])
        outcome.results.write_csv(files[1])
        outcome.blocks.write_csv(files[2])
        outcome.summary.write_csv(files[3])
        outcome.pairs.write_csv(files[4])
        outcome.sensitivity.write_parquet(files[5])
        outcome.conventions.write_csv(files[6])
    except OSError as error:
        raise DflogError(f"{error.filename or out}: cannot write the study tables "
                         f"({error.strerror})") from None
    return files
