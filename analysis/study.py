"""A declared experiment (``dflog study SPEC.toml --out DIR``): configurations x recordings x
metrics, with per-configuration means and paired statistics.

The spec (TOML; paths are relative to the spec's folder)::

    [study]
    name = "paper-study"
    description = "..."                       # optional
    metrics = ["f1", "iou", "chamfer_m", "brier", "match_bits"]   # of analysis.metrics
    resamples = 10000                         # bootstrap resamples (optional)
    seed = 0                                  # bootstrap seed (optional)

    [base]                                    # BuildConfig keys every configuration starts from
    resolution = 0.05

    [[configuration]]                         # one per map-making reading
    name = "paper"
    grid = "fused"                            # the grid judged (default fused), REPORT_GRIDS
    fusion = "bayes-trust"                    # any BuildConfig key, over [base]

    [recordings]
    files = ["../runs/"]                      # .mcap files, folders, globs (optional)
    rooms = ["env1", "env2"]                  # shipped simulator rooms (optional)...
    seeds = [1, 2, 3]                         # ...each simulated with every seed

    [[pair]]                                  # a paired comparison: a - b
    a = "paper"
    b = "common-threshold"

Everything is checked before any build: an unknown key, configuration, grid, metric or room,
or a configuration ``check_config`` refuses, is a DflogError naming the file and the key.

Configurations that differ only in what happens after the LGMs (``POST_LGM_KEYS``: filters,
fusion, baselines, trust) share one build per recording: the LGMs are built once and each
configuration's grid is derived from them (``MapBuild.grids(config=...)``), which gives the same
grids as building it alone. Jobs run through the batch engine (``analysis.batch.run_jobs``:
local processes or a Dask cluster), one per (recording, LGM group).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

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
from analysis.build import REPORT_GRIDS, BuildConfig, check_config, iter_build
from analysis.jobs import open_scored
from analysis.metrics import METRIC_NAMES, METRIC_SENSE
from analysis.outputs import ProbabilityGrid
from analysis.readings import ConventionalParams
from analysis.stats import DEFAULT_RESAMPLES, DEFAULT_SEED, paired_difference
from dflog.errors import DflogError
from dflog.world.environments import shipped_environments

SECTIONS = {"study", "base", "configuration", "recordings", "pair"}
STUDY_KEYS = {"name", "description", "metrics", "resamples", "seed"}
RECORDING_KEYS = {"files", "rooms", "seeds"}
PAIR_KEYS = {"a", "b"}
DEFAULT_METRICS = ("f1", "iou", "chamfer_m", "brier", "match_bits")
DEFAULT_GRID = "fused"
CONFIG_KEYS = tuple(f.name for f in dataclasses.fields(BuildConfig))
# Keys that change only what is derived from the LGMs, not the LGMs themselves.
POST_LGM_KEYS = frozenset({"filter_preset", "fusion", "conventional", "conventional_baseline",
                           "sonar_trust", "laser_trust"})
# A study scores final maps; the snapshot schedule is not a reading of the paper.
FIXED_KEYS = {"snapshot": "end"}

Options = tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Configuration:
    """A named reading: BuildConfig keyword arguments (over the base) and the grid judged."""

    name: str
    grid: str
    options: Options


@dataclass(frozen=True)
class StudySpec:
    """A checked spec (``load_spec``)."""

    source: str
    name: str
    description: str
    metrics: tuple[str, ...]
    configurations: tuple[Configuration, ...]
    files: tuple[str, ...]          # as given, resolved against the spec's folder
    rooms: tuple[str, ...]          # shipped simulator rooms, each simulated with every seed
    seeds: tuple[int, ...]
    pairs: tuple[tuple[str, str], ...]
    resamples: int = DEFAULT_RESAMPLES
    seed: int = DEFAULT_SEED


def load_spec(path: str | Path, base: dict[str, Any] | None = None) -> StudySpec:
    """Read and check a study spec; DflogError naming the file and the key on bad input.
    ``base``: BuildConfig keyword arguments under the spec's ``[base]`` (which overrides them;
    ``dflog study --config BUILD.toml``)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DflogError(f"{path}: study spec not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise DflogError(f"{path}: not a readable TOML study spec ({error})") from None
    return parse_spec(data, str(path), path.parent, base)


def parse_spec(data: dict[str, Any], source: str, folder: Path = Path("."),
               base: dict[str, Any] | None = None) -> StudySpec:
    """A checked spec from parsed TOML; ``source`` names the file in errors; ``base`` as for
    ``load_spec``."""
    given_base = {k: v for k, v in (base or {}).items() if k not in FIXED_KEYS}
    def fail(where: str, message: str) -> DflogError:
        return DflogError(f"{source}: {where}: {message}")

    def check_keys(table: object, allowed: set[str] | tuple[str, ...], where: str) -> dict:
        if not isinstance(table, dict):
            raise fail(where, "expected a table")
        unknown = sorted(set(table) - set(allowed))
        if unknown:
            raise fail(where, f"unknown key {unknown[0]!r}, expected one of "
                              f"{', '.join(sorted(allowed))}")
        return table

    check_keys(data, SECTIONS, "the spec")
    study = check_keys(data.get("study", {}), STUDY_KEYS, "[study]")
    name = study.get("name", Path(source).stem)
    description = study.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise fail(f"[study] {key}", f"{value!r}, expected a string")
    metrics = study.get("metrics", list(DEFAULT_METRICS))
    if not (isinstance(metrics, list) and metrics):
        raise fail("[study] metrics", f"{metrics!r}, expected a list of metric names")
    for metric in metrics:
        if metric not in METRIC_NAMES:
            raise fail("[study] metrics", f"unknown metric {metric!r}, expected one of "
                                          f"{', '.join(METRIC_NAMES)}")
    resamples, seed = study.get("resamples", DEFAULT_RESAMPLES), study.get("seed", DEFAULT_SEED)
    for key, value, least in (("resamples", resamples, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise fail(f"[study] {key}", f"{value!r}, expected an integer >= {least}")

    base = {**given_base, **dict(_config_options(
        check_keys(data.get("base", {}), CONFIG_KEYS, "[base]"), "[base]", fail))}
    tables = data.get("configuration", [])
    if not (isinstance(tables, list) and tables):
        raise fail("[[configuration]]", "expected at least one configuration table")
    configurations: list[Configuration] = []
    for index, table in enumerate(tables):
        where = f"configuration[{index}]"
        check_keys(table, {"name", "grid", *CONFIG_KEYS}, where)
        config_name = table.get("name")
        if not isinstance(config_name, str) or not config_name:
            raise fail(f"{where} name", f"{config_name!r}, expected a non-empty string")
        where = f"configuration {config_name!r}"
        if config_name in {c.name for c in configurations}:
            raise fail(where, "named twice, expected unique configuration names")
        grid = table.get("grid", DEFAULT_GRID)
        if grid not in REPORT_GRIDS:
            raise fail(f"{where} grid", f"{grid!r}, expected one of {', '.join(REPORT_GRIDS)}")
        own = _config_options({k: v for k, v in table.items() if k not in ("name", "grid")},
                              where, fail)
        options = {**base, **dict(own), **FIXED_KEYS}
        try:
            check_config(BuildConfig(**options))
        except DflogError as error:
            raise fail(where, str(error)) from None
        except (TypeError, ValueError, IndexError) as error:
            raise fail(where, f"a key of the wrong type ({error})") from None
        configurations.append(Configuration(config_name, grid, tuple(sorted(options.items()))))

    recordings = check_keys(data.get("recordings", {}), RECORDING_KEYS, "[recordings]")
    files = recordings.get("files", [])
    rooms = recordings.get("rooms", [])
    seeds = recordings.get("seeds", [1])
    for key, value, kind in (("files", files, str), ("rooms", rooms, str), ("seeds", seeds, int)):
        if not (isinstance(value, list)
                and all(isinstance(v, kind) and not isinstance(v, bool) for v in value)):
            raise fail(f"[recordings] {key}", f"{value!r}, expected a list of "
                                              f"{'strings' if kind is str else 'integers'}")
    known_rooms = shipped_environments()
    for room in rooms:
        if room not in known_rooms:
            raise fail("[recordings] rooms", f"unknown room {room!r}, expected one of "
                                             f"{', '.join(known_rooms)}")
    if rooms and not seeds:
        raise fail("[recordings] seeds", "empty, expected at least one seed for the rooms")
    if len(set(seeds)) != len(seeds):
        raise fail("[recordings] seeds", f"{seeds!r} repeats a seed")
    if not files and not rooms:
        raise fail("[recordings]", "expected files or rooms to study")
    resolved = tuple(str(folder / f) if not Path(f).is_absolute() else f for f in files)

    names = {c.name for c in configurations}
    pairs: list[tuple[str, str]] = []
    for index, table in enumerate(data.get("pair", [])):
        where = f"pair[{index}]"
        check_keys(table, PAIR_KEYS, where)
        for key in ("a", "b"):
            if table.get(key) not in names:
                raise fail(f"{where} {key}", f"{table.get(key)!r}, expected a configuration "
                                             f"name: {', '.join(sorted(names))}")
        if table["a"] == table["b"]:
            raise fail(where, f"compares {table['a']!r} with itself")
        pairs.append((table["a"], table["b"]))
    return StudySpec(source, name, description, tuple(metrics), tuple(configurations), resolved,
                     tuple(rooms), tuple(seeds) if rooms else (), tuple(pairs), resamples,
                     seed)


def _config_options(table: dict[str, Any], where: str, fail: Any) -> Options:
    """BuildConfig keyword arguments from TOML values: arrays become tuples, the
    ``conventional`` table a ConventionalParams."""
    options: dict[str, Any] = {}
    for key, value in table.items():
        if key in FIXED_KEYS:
            raise fail(f"{where} {key}", f"a study scores the final maps ({key} = "
                                         f"{FIXED_KEYS[key]!r}); remove the key")
        if key == "conventional":
            if not isinstance(value, dict):
                raise fail(f"{where} conventional", "expected a table of t_occ, t_free, "
                                                    "neighbourhood, output")
            allowed = {f.name for f in dataclasses.fields(ConventionalParams)}
            unknown = sorted(set(value) - allowed)
            if unknown:
                raise fail(f"{where} conventional", f"unknown key {unknown[0]!r}, expected one "
                                                    f"of {', '.join(sorted(allowed))}")
            try:
                value = ConventionalParams(**value)
            except DflogError as error:
                raise fail(f"{where} conventional", str(error)) from None
        elif isinstance(value, list):
            value = tuple(value)
        options[key] = value
    return tuple(sorted(options.items()))


# -- the jobs ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class StudyJob(MetricsJob):
    """One recording, one build of its LGMs, every configuration of ``variants`` derived from it:
    (configuration name, grid, BuildConfig options)."""

    variants: tuple[Configuration, ...] = ()
    metric_names: tuple[str, ...] = DEFAULT_METRICS
    keep_grids: bool = False       # return the judged grids (for the figures)


@dataclass
class StudyResult(RecordingResult):
    """A recording's rows: tidy metric rows with a ``configuration`` column, sample-block means,
    and the judged grids when asked (configuration -> grid)."""

    blocks: list[dict[str, object]] = field(default_factory=list)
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
    return [StudyJob(recording, grids=(), build_options=variants[0].options,
                     variants=tuple(variants), metric_names=spec.metrics,
                     keep_grids=recording in figure_recordings)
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
    truth = blueprint_on(blueprint, build.frame)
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
        for row in evaluate_grids(job.recording, result.environment, grids, blueprint, scored,
                                  truth_by_frame={build.frame: truth}):
            if row["metric"] in job.metric_names:
                result.metrics.append({**row, "configuration": variant.name})
        for block in blueprint.samples:
            row0, col0, rows, cols = map_block(block.name, block.row, block.col, block.rows,
                                               block.cols, blueprint.frame, grid.frame)
            values = grid.prob[row0:row0 + rows, col0:col0 + cols]
            result.blocks.append({"configuration": variant.name, "recording": job.recording,
                                  "environment": result.environment, "sample": block.name,
                                  "truth": block.truth, "cells": int(values.size),
                                  "mean": float(values.mean())})
        if job.keep_grids:
            result.grids[variant.name] = grid
    if job.keep_grids:
        result.truth = truth


# -- the results -------------------------------------------------------------------------------

RESULT_SCHEMA = {"configuration": pl.String, "grid": pl.String, "recording": pl.String,
                 "environment": pl.String, "seed": pl.String, "metric": pl.String,
                 "value": pl.Float64}
BLOCK_SCHEMA = {"configuration": pl.String, "recording": pl.String, "environment": pl.String,
                "sample": pl.String, "truth": pl.String, "cells": pl.Int64, "mean": pl.Float64}


@dataclass
class StudyOutcome:
    """Everything a study measured: ``results`` one row per configuration x recording x metric
    (in spec order), sample-block means, per-configuration summaries, paired comparisons, the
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


def summarise(spec: StudySpec, recordings: list[str],
              results: Sequence[RecordingResult]) -> StudyOutcome:
    """The tables of a study from its job results."""
    failures = [(r.recording, r.failure) for r in results if r.failure is not None]
    failed = {recording for recording, _ in failures}
    metric_rows, block_rows = [], []
    grids: dict[str, tuple[dict[str, ProbabilityGrid], np.ndarray]] = {}
    for result in results:
        if result.failure is not None or result.recording in failed:
            continue  # a recording counts whole or not at all, so every pair stays paired
        assert isinstance(result, StudyResult)
        for row in result.metrics:
            metric_rows.append({**{k: row[k] for k in RESULT_SCHEMA if k in row},
                                "seed": result.seed})
        block_rows += result.blocks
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
    summary = table.group_by("configuration", "metric", maintain_order=True).agg(
        pl.col("value").count().alias("n"), pl.col("value").mean().alias("mean"),
        pl.col("value").std().alias("sd"))
    return StudyOutcome(spec, [r for r in recordings if r not in failed], table, blocks, summary,
                        paired_table(spec, table), grids, failures)


def paired_table(spec: StudySpec, table: pl.DataFrame) -> pl.DataFrame:
    """Per pair and metric: the paired difference a - b, its 95% bootstrap interval and the win
    count (``analysis.stats.paired_difference``)."""
    rows = []
    for a, b in spec.pairs:
        for metric in spec.metrics:
            values = {}
            for name in (a, b):
                part = table.filter((pl.col("configuration") == name)
                                    & (pl.col("metric") == metric))
                values[name] = dict(zip(part["recording"], part["value"], strict=True))
            common = [r for r in values[a] if r in values[b]]
            diff = paired_difference(np.array([values[a][r] for r in common]),
                                     np.array([values[b][r] for r in common]),
                                     METRIC_SENSE[metric], spec.resamples, spec.seed)
            rows.append({"a": a, "b": b, "metric": metric, **dataclasses.asdict(diff)})
    schema = {"a": pl.String, "b": pl.String, "metric": pl.String, "n": pl.Int64,
              "mean": pl.Float64, "low": pl.Float64, "high": pl.Float64, "a_wins": pl.Int64,
              "b_wins": pl.Int64, "ties": pl.Int64, "missing": pl.Int64}
    return pl.DataFrame(rows, schema=schema, orient="row")


# -- study.md ----------------------------------------------------------------------------------


def _num(value: float | None, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{value:+.{digits}f}" if digits else f"{value}"


def study_markdown(outcome: StudyOutcome, command: str = "",
                   figures: Sequence[str] = ()) -> str:
    """One screen: what was compared, the headline table (mean and sd per configuration and
    metric), the paired results and the figures."""
    spec = outcome.spec
    environments = sorted(set(outcome.results["environment"].to_list()))
    lines = [f"# Study: {spec.name}", ""]
    if spec.description:
        lines += [spec.description, ""]
    lines += [f"{len(spec.configurations)} configurations x {len(outcome.recordings)} recordings "
              f"({', '.join(environments)}); metrics: {', '.join(spec.metrics)}. "
              "Higher is better for f1, iou, match_bits; lower for brier and the distances "
              "(docs/metrics.md).", ""]
    if command:
        lines += [f"Reproduce: `{command}`", ""]
    lines += ["| configuration | grid | keys | " + " | ".join(spec.metrics) + " |",
              "|---|---|---|" + "---:|" * len(spec.metrics)]
    stats = {(r["configuration"], r["metric"]): r for r in outcome.summary.iter_rows(named=True)}
    for configuration in spec.configurations:
        cells = []
        for metric in spec.metrics:
            row = stats.get((configuration.name, metric))
            cells.append("n/a" if row is None else
                         f"{row['mean']:.3f} ± {row['sd']:.3f}" if row["sd"] is not None
                         else f"{row['mean']:.3f}")
        lines.append(f"| {configuration.name} | {configuration.grid} | "
                     f"{_differing(configuration)} | " + " | ".join(cells) + " |")
    lines += ["", "Mean ± sd over recordings (rooms x seeds).", ""]
    if outcome.pairs.height:
        lines += ["## Paired differences (a - b, 95% bootstrap interval, wins a/b/ties)", "",
                  "| a | b | " + " | ".join(spec.metrics) + " |",
                  "|---|---|" + "---|" * len(spec.metrics)]
        for (a, b), rows in outcome.pairs.group_by("a", "b", maintain_order=True):
            by_metric = {r["metric"]: r for r in rows.iter_rows(named=True)}
            cells = []
            for metric in spec.metrics:
                r = by_metric[metric]
                cells.append(f"{r['mean']:+.4f} [{r['low']:+.4f}, {r['high']:+.4f}] "
                             f"{r['a_wins']}/{r['b_wins']}/{r['ties']}")
            lines.append(f"| {a} | {b} | " + " | ".join(cells) + " |")
        lines += ["", f"Bootstrap: {spec.resamples} resamples of the recordings, seed "
                      f"{spec.seed}; a win is a recording where a is better in the metric's "
                      "sense.", ""]
    by_env = _per_environment(outcome)
    if by_env:
        lines += by_env
    if outcome.failures:
        lines += ["## Failed recordings (left out of every table)", ""]
        lines += [f"- {recording}: {message}" for recording, message in outcome.failures]
        lines.append("")
    if figures:
        lines += ["## Figures", ""] + [f"![{Path(f).stem}]({f})" for f in figures] + [""]
    return "\n".join(lines)


def _per_environment(outcome: StudyOutcome) -> list[str]:
    """Per pair, the room-by-room mean difference of the last metric (MATCH by default) and the
    first (F1): where a wins and where it loses."""
    spec = outcome.spec
    if not spec.pairs or outcome.results.height == 0:
        return []
    table = outcome.results
    environments = sorted(set(table["environment"].to_list()))
    lines = ["## Per room (mean a - b over seeds)", "",
             "| a | b | metric | " + " | ".join(environments) + " |",
             "|---|---|---|" + "---:|" * len(environments)]
    for a, b in spec.pairs:
        for metric in dict.fromkeys((spec.metrics[0], spec.metrics[-1])):
            cells = []
            for environment in environments:
                part = table.filter((pl.col("environment") == environment)
                                    & (pl.col("metric") == metric))
                va = dict(part.filter(pl.col("configuration") == a)
                          .select("recording", "value").iter_rows())
                vb = dict(part.filter(pl.col("configuration") == b)
                          .select("recording", "value").iter_rows())
                diffs = [va[r] - vb[r] for r in va if r in vb]
                cells.append(f"{np.mean(diffs):+.3f}" if diffs else "n/a")
            lines.append(f"| {a} | {b} | {metric} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _differing(configuration: Configuration) -> str:
    """The keys in which a configuration differs from the BuildConfig defaults."""
    defaults = BuildConfig()
    keys = [f"{k}={_short(v)}" for k, v in configuration.options
            if k not in FIXED_KEYS and getattr(defaults, k) != v]
    return ", ".join(keys) or "defaults"


def _short(value: object) -> str:
    if isinstance(value, ConventionalParams):
        return f"({value.t_free:g}/{value.t_occ:g}, k={value.neighbourhood}, {value.output})"
    return str(value)


def write_tables(outcome: StudyOutcome, out: Path) -> list[Path]:
    """results.parquet, results.csv (one row per configuration x recording x metric), blocks.csv,
    summary.csv and pairs.csv in ``out``."""
    files = [out / "results.parquet", out / "results.csv", out / "blocks.csv",
             out / "summary.csv", out / "pairs.csv"]
    try:
        outcome.results.write_parquet(files[0])
        outcome.results.write_csv(files[1])
        outcome.blocks.write_csv(files[2])
        outcome.summary.write_csv(files[3])
        outcome.pairs.write_csv(files[4])
    except OSError as error:
        raise DflogError(f"{error.filename or out}: cannot write the study tables "
                         f"({error.strerror})") from None
    return files
