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
from analysis.match import match_bits
from analysis.metrics import (
    BOUNDARY_TOLERANCES,
    METRIC_NAMES,
    METRIC_SENSE,
    MetricOptions,
    brier_score,
    clamped_scores,
    occupancy_confusion,
)
from analysis.observable import faces_only, observable, plan_views
from analysis.outputs import ProbabilityGrid
from analysis.readings import ConventionalParams
from analysis.stats import (
    DEFAULT_RESAMPLES,
    DEFAULT_SEED,
    ClusteredDifference,
    clustered_difference,
    holm,
    verdict,
)
from dflog.errors import DflogError
from dflog.world.environments import shipped_environments
from dflog.world.files import read_text

SECTIONS = {"study", "base", "configuration", "recordings", "pair", "evaluation"}
STUDY_KEYS = {"name", "description", "metrics", "resamples", "seed"}
RECORDING_KEYS = {"files", "rooms", "seeds", "generated_rooms", "generated_seeds"}
PAIR_KEYS = {"a", "b", "primary"}
EVALUATION_KEYS = {"clamp", "walls", "alpha", "margins", "sweep"}
SWEEP_KEYS = {"clamp", "walls"}
DEFAULT_METRICS = ("boundary_f_k1", "f1", "chamfer_m", "brier_clamped", "match_bits_clamped")
WALL_CONVENTIONS = ("drawn", "faces")
GENERATED_PREFIX = "random:"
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
class Evaluation:
    """How the maps are scored (the spec's ``[evaluation]``), every choice named.

    ``clamp``: the bounds every map's probabilities go through before ``match_bits_clamped`` and
    ``brier_clamped``; ``walls``: the truth of the exact-cell and probabilistic metrics,
    ``drawn`` (every cell of the blueprint's walls) or ``faces`` (only the observable faces are
    walls, the cells behind them unscored); ``alpha``: the tests' level; ``margins``: metric ->
    the difference within which two configurations tie (wins, equivalence tests; 0 when not
    given); ``sweep_clamps``, ``sweep_walls``: the conventions of the sensitivity table (each
    boundary tolerance k = 0..3 is swept too: those scores are always computed).
    """

    clamp: tuple[float, float] = (0.02, 0.98)
    walls: str = "drawn"
    alpha: float = 0.05
    margins: tuple[tuple[str, float], ...] = ()
    sweep_clamps: tuple[tuple[float, float], ...] = ((0.001, 0.999), (0.02, 0.98), (0.2, 0.8))
    sweep_walls: tuple[str, ...] = WALL_CONVENTIONS

    def margin(self, metric: str) -> float:
        """The tie margin of ``metric`` (0 when the spec gives none)."""
        return dict(self.margins).get(metric, 0.0)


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
    generated_rooms: int = 0        # rooms random:1..N (dflog.world.generated)...
    generated_seeds: tuple[int, ...] = ()   # ...each simulated with every one of these seeds
    primary: tuple[tuple[str, str], ...] = ()   # the pairs declared primary (not Holm-adjusted)
    evaluation: Evaluation = field(default_factory=Evaluation)

    @property
    def generated(self) -> tuple[str, ...]:
        """The generated rooms' names, ``random:1`` ... ``random:N``."""
        return tuple(f"{GENERATED_PREFIX}{n}" for n in range(1, self.generated_rooms + 1))


def load_spec(path: str | Path, base: dict[str, Any] | None = None) -> StudySpec:
    """Read and check a study spec; DflogError naming the file and the key on bad input.
    ``base``: BuildConfig keyword arguments under the spec's ``[base]`` (which overrides them;
    ``dflog study --config BUILD.toml``)."""
    path = Path(path)
    # read_text refuses a FIFO, a device or a folder instead of waiting on it.
    text = read_text(path, "study spec", DflogError)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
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
    generated = recordings.get("generated_rooms", 0)
    if isinstance(generated, bool) or not isinstance(generated, int) or generated < 0:
        raise fail("[recordings] generated_rooms", f"{generated!r}, expected an integer >= 0")
    generated_seeds = recordings.get("generated_seeds", [1])
    if not (isinstance(generated_seeds, list) and generated_seeds and all(
            isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in generated_seeds)):
        raise fail("[recordings] generated_seeds", f"{generated_seeds!r}, expected a non-empty "
                                                   "list of integers >= 0")
    if len(set(generated_seeds)) != len(generated_seeds):
        raise fail("[recordings] generated_seeds", f"{generated_seeds!r} repeats a seed")
    for seed_value in seeds:
        if seed_value < 0:
            raise fail("[recordings] seeds", f"{seed_value!r}, expected integers >= 0")
    if not files and not rooms and not generated:
        raise fail("[recordings]", "expected files, rooms or generated_rooms to study")
    resolved = tuple(str(folder / f) if not Path(f).is_absolute() else f for f in files)

    names = {c.name for c in configurations}
    pairs: list[tuple[str, str]] = []
    primary: list[tuple[str, str]] = []
    for index, table in enumerate(data.get("pair", [])):
        where = f"pair[{index}]"
        check_keys(table, PAIR_KEYS, where)
        for key in ("a", "b"):
            if not isinstance(table.get(key), str) or table[key] not in names:
                raise fail(f"{where} {key}", f"{table.get(key)!r}, expected a configuration "
                                             f"name: {', '.join(sorted(names))}")
        if table["a"] == table["b"]:
            raise fail(where, f"compares {table['a']!r} with itself")
        if (table["a"], table["b"]) in pairs:
            raise fail(where, f"compares {table['a']!r} with {table['b']!r} a second time")
        if not isinstance(table.get("primary", False), bool):
            raise fail(f"{where} primary", f"{table['primary']!r}, expected true or false")
        pairs.append((table["a"], table["b"]))
        if table.get("primary", False):
            primary.append(pairs[-1])
    evaluation = _evaluation(data.get("evaluation", {}), check_keys, fail)
    return StudySpec(source, name, description, tuple(metrics), tuple(configurations), resolved,
                     tuple(rooms), tuple(seeds) if rooms else (), tuple(pairs), resamples,
                     seed, generated, tuple(generated_seeds) if generated else (),
                     tuple(primary), evaluation)


def _evaluation(table: object, check_keys: Any, fail: Any) -> Evaluation:
    """The ``[evaluation]`` table, checked."""
    table = check_keys(table, EVALUATION_KEYS, "[evaluation]")
    defaults = Evaluation()

    def clamp(value: object, where: str) -> tuple[float, float]:
        if not (isinstance(value, list) and len(value) == 2 and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value)
                and 0.0 <= value[0] < 0.5 < value[1] <= 1.0):
            raise fail(where, f"{value!r}, expected [low, high] with 0 <= low < 0.5 < high <= 1")
        return float(value[0]), float(value[1])

    def walls(value: object, where: str) -> str:
        if value not in WALL_CONVENTIONS:
            raise fail(where, f"{value!r}, expected one of {', '.join(WALL_CONVENTIONS)}")
        return str(value)

    alpha = table.get("alpha", defaults.alpha)
    if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not 0.0 < alpha < 1.0:
        raise fail("[evaluation] alpha", f"{alpha!r}, expected a number between 0 and 1")
    margins = check_keys(table.get("margins", {}), METRIC_NAMES, "[evaluation] margins")
    for metric, value in margins.items():
        if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
            raise fail(f"[evaluation] margins {metric}", f"{value!r}, expected a number >= 0")
    sweep = check_keys(table.get("sweep", {}), SWEEP_KEYS, "[evaluation] sweep")
    clamps = sweep.get("clamp", [list(c) for c in defaults.sweep_clamps])
    wall_sweep = sweep.get("walls", list(defaults.sweep_walls))
    for key, value in (("clamp", clamps), ("walls", wall_sweep)):
        if not (isinstance(value, list) and value):
            raise fail(f"[evaluation] sweep {key}", f"{value!r}, expected a non-empty list")
    return Evaluation(
        clamp=clamp(table["clamp"], "[evaluation] clamp") if "clamp" in table
        else defaults.clamp,
        walls=walls(table.get("walls", defaults.walls), "[evaluation] walls"),
        alpha=float(alpha),
        margins=tuple(sorted((m, float(v)) for m, v in margins.items())),
        sweep_clamps=tuple(dict.fromkeys(clamp(c, "[evaluation] sweep clamp") for c in clamps)),
        sweep_walls=tuple(dict.fromkeys(walls(w, "[evaluation] sweep walls")
                                        for w in wall_sweep)))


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
    from analysis.build.plan import plan_build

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
        [values[a][r][0] for r in common], METRIC_SENSE.get(margin_metric, 0),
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


# -- study.md ----------------------------------------------------------------------------------


def study_markdown(outcome: StudyOutcome, command: str = "",
                   figures: Sequence[str] = ()) -> str:
    """What was compared, how it was scored, the headline table, the paired verdicts with rooms
    as the unit, which verdicts hold across the scoring conventions, Table 1 over seeds, the
    rooms one by one and the figures."""
    spec = outcome.spec
    environments = sorted(set(outcome.results["environment"].to_list()))
    lines = [f"# Study: {spec.name}", ""]
    if spec.description:
        lines += [spec.description, ""]
    evaluation = spec.evaluation
    margins = ", ".join(f"{m} {v:g}" for m, v in evaluation.margins) or "none"
    lines += [f"{len(spec.configurations)} configurations x {len(outcome.recordings)} recordings "
              f"of {len(environments)} rooms; metrics: {', '.join(spec.metrics)} "
              "(docs/metrics.md). The unit of evidence is the room: each room's seeds are "
              "averaged first.", "",
              f"Scoring: boundary scores against the faces the rig could observe; exact-cell "
              f"and probabilistic metrics with walls {evaluation.walls}; `*_clamped` scores "
              f"after one clamp [{evaluation.clamp[0]:g}, {evaluation.clamp[1]:g}] for every "
              f"map; tie margins: {margins}; alpha {evaluation.alpha:g}.", ""]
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
    lines += ["", "Mean ± sd over recordings.", ""]
    lines += _pairs_section(outcome)
    lines += _conventions_section(outcome)
    lines += _table1_section(outcome)
    lines += _per_room(outcome)
    if outcome.failures:
        lines += ["## Failed recordings (left out of every table)", ""]
        lines += [f"- {recording}: {message}" for recording, message in outcome.failures]
        lines.append("")
    if figures:
        lines += ["## Figures", ""] + [f"![{Path(f).stem}]({f})" for f in figures] + [""]
    return "\n".join(lines)


def _pairs_section(outcome: StudyOutcome) -> list[str]:
    spec = outcome.spec
    if not outcome.pairs.height:
        return []
    lines = ["## Paired differences (a - b)", "",
             "Mean of the room means, its 95% room-clustered bootstrap interval, rooms won by "
             "a/b/tied within the margin, and the verdict. Primary pairs are tested as "
             "declared; the others are exploratory, their p-values Holm-adjusted over every "
             "exploratory pair and metric.", ""]
    for primary, title in ((True, "### Primary"), (False, "### Exploratory")):
        part = outcome.pairs.filter(pl.col("primary") == primary)
        if not part.height:
            continue
        lines += [title, "", "| a | b | " + " | ".join(spec.metrics) + " |",
                  "|---|---|" + "---|" * len(spec.metrics)]
        for (a, b), rows in part.group_by("a", "b", maintain_order=True):
            by_metric = {r["metric"]: r for r in rows.iter_rows(named=True)}
            cells = [_pair_cell(by_metric[metric]) for metric in spec.metrics]
            lines.append(f"| {a} | {b} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [f"Bootstrap: {spec.resamples} resamples of the rooms and, within each, of its "
              f"seeds (seed {spec.seed}). A verdict \"a better\" needs the interval to exclude "
              "0 and the (adjusted) t-test on room means p < alpha; \"equivalent\" the two "
              "one-sided tests at the margin; else \"inconclusive\" (analysis/stats.py). "
              "The naive interval over recordings is in pairs.csv, for comparison.", ""]
    return lines


def _pair_cell(row: dict[str, Any]) -> str:
    return (f"{row['mean']:+.4f} [{row['low']:+.4f}, {row['high']:+.4f}] "
            f"{row['room_a_wins']}/{row['room_b_wins']}/{row['room_ties']} "
            f"**{row['verdict']}**")


def _conventions_section(outcome: StudyOutcome) -> list[str]:
    table = outcome.conventions
    if not table.height:
        return []
    pairs = list(dict.fromkeys(zip(table["a"], table["b"], strict=True)))
    lines = ["## Do the verdicts depend on the scoring convention?", "",
             "Each declared pair scored under every convention of the sweep (boundary "
             "tolerance k, wall convention, clamp); the room-clustered mean difference and the "
             "verdict at the unadjusted p.", "",
             "| family | convention | " + " | ".join(f"{a} - {b}" for a, b in pairs) + " |",
             "|---|---|" + "---|" * len(pairs)]
    cells: dict[tuple[str, str], dict[tuple[str, str], dict[str, Any]]] = {}
    for row in table.iter_rows(named=True):
        cells.setdefault((row["family"], row["convention"]), {})[(row["a"], row["b"])] = row
    for (family, convention), by_pair in cells.items():
        lines.append(f"| {family} | {convention} | " + " | ".join(
            f"{by_pair[p]['mean']:+.4f} {by_pair[p]['verdict']}" for p in pairs) + " |")
    lines += ["", "Across the sweep:", ""]
    for a, b in pairs:
        for family in ("geometry", "calibration"):
            part = table.filter((pl.col("a") == a) & (pl.col("b") == b)
                                & (pl.col("family") == family))
            verdicts = dict.fromkeys(part["verdict"].to_list())
            if len(verdicts) == 1:
                lines.append(f"- {a} - {b}, {family}: **holds** ({next(iter(verdicts))} under "
                             f"all {part.height} conventions).")
            else:
                counts = ", ".join(f"{v} under {part.filter(pl.col('verdict') == v).height}"
                                   for v in verdicts)
                lines.append(f"- {a} - {b}, {family}: **flips** ({counts}).")
    return [*lines, ""]


def _table1_section(outcome: StudyOutcome) -> list[str]:
    """Table 1 over seeds: each block's mean per recording, then mean ± sd over the recordings
    of its room, for the first declared pair's two configurations."""
    spec = outcome.spec
    if not outcome.blocks.height or not spec.pairs:
        return []
    a, b = (spec.primary or spec.pairs)[0]
    grouped = outcome.blocks.filter(pl.col("configuration").is_in([a, b])).group_by(
        "environment", "sample", "truth", "added", "configuration", maintain_order=True).agg(
        pl.col("cells").first(), pl.col("mean").mean().alias("m"),
        pl.col("mean").std().alias("sd"), pl.col("mean").count().alias("n"))
    by_key = {(r["environment"], r["sample"], r["configuration"]): r
              for r in grouped.iter_rows(named=True)}
    lines = ["## Table 1 over seeds", "",
             f"Each sample block's mean probability, mean ± sd over its room's seeds, for {b} "
             f"(the paper's Stepan column) and {a} (its DF column). Blocks marked *added* are "
             "not in the paper.", "",
             f"| room | block | truth | cells | seeds | {b} | {a} |",
             "|---|---|---|---:|---:|---:|---:|"]
    for key in dict.fromkeys((r["environment"], r["sample"]) for r in grouped.iter_rows(
            named=True)):
        ra, rb = by_key.get((*key, a)), by_key.get((*key, b))
        if ra is None or rb is None:
            continue
        name = f"{key[1]} *added*" if ra["added"] else key[1]
        lines.append(f"| {key[0]} | {name} | {ra['truth']} | {ra['cells']} | {ra['n']} | "
                     f"{_mean_sd(rb)} | {_mean_sd(ra)} |")
    return [*lines, ""]


def _mean_sd(row: dict[str, Any]) -> str:
    return f"{row['m']:.3f} ± {row['sd']:.3f}" if row["sd"] is not None else f"{row['m']:.3f}"


def _per_room(outcome: StudyOutcome) -> list[str]:
    """Per room, the mean difference over its seeds of the first metric for each declared pair
    (the primary ones, else every pair): where a wins and where it loses."""
    spec = outcome.spec
    pairs = spec.primary or spec.pairs
    if not pairs or outcome.results.height == 0:
        return []
    metric = spec.metrics[0]
    part = outcome.results.filter(pl.col("metric") == metric)
    wide = part.pivot(on="configuration", index=["recording", "environment"], values="value")
    environments = list(dict.fromkeys(wide["environment"].to_list()))
    lines = [f"## Per room ({metric}, mean a - b over the room's seeds)", "",
             "| room | " + " | ".join(f"{a} - {b}" for a, b in pairs) + " |",
             "|---|" + "---:|" * len(pairs)]
    for environment in environments:
        rows = wide.filter(pl.col("environment") == environment)
        cells = [f"{(rows[a] - rows[b]).mean():+.3f}" if a in rows.columns and b in rows.columns
                 else "n/a" for a, b in pairs]
        lines.append(f"| {environment} | " + " | ".join(cells) + " |")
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
