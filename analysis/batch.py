"""Blueprint metrics and Table 1 over many recordings, in parallel.

One job per recording: build the maps, put the recording's blueprint on the grid frame, score every
requested grid and fill the Table 1 rows of its sample blocks. Jobs run in this process, on local
worker processes (spawned, so they work the same on every platform), or on a Dask cluster
(``analysis.cluster``); the job and its result (``analysis.jobs``) are what both share. A
recording that fails is reported with its error; the others go on.
"""

from __future__ import annotations

import glob
import multiprocessing
import os
import signal
import traceback
from collections.abc import Callable, Generator, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from analysis.align import blueprint_on
from analysis.jobs import Evaluator, MetricsJob, RecordingResult, open_scored
from analysis.metrics import blueprint_metrics
from analysis.observable import observable, plan_views
from analysis.rebuild import BASELINE_GRIDS, BuildConfig, check_config, iter_build
from analysis.table1 import (
    CONVENTIONAL_GRID,
    DF_GRID,
    check_std_formula,
    table1_frame,
    table1_rows,
)
from dflog.errors import DflogError
from dflog.world.blueprint import Blueprint, GridFrame

if TYPE_CHECKING:
    from analysis.outputs import ProbabilityGrid

# Called in this process before the first job and as each result comes in; it may raise to stop
# the batch (dflog's commands pass the re-raise of a Ctrl-C that C code dropped).
Step = Callable[[], None]


def no_step() -> None:
    """The default ``Step``: nothing stops the batch but a signal raised where it lands."""


@dataclass
class BatchResult:
    """Tidy metrics (recording, environment, grid, metric, value[, step]), Table 1, problems."""

    metrics: pl.DataFrame
    table1: pl.DataFrame
    problems: list[tuple[str, str]]   # (recording or input, message)
    succeeded: int = 0                # recordings measured (those without a failure)



def collect_recordings(inputs: Sequence[str]) -> tuple[list[str], list[tuple[str, str]]]:
    """Recording paths named by files, directories (all ``*.mcap`` below) and glob patterns.

    Returns the paths in input order without repeats, and a problem for each input that named
    nothing (the others still count). When no input names a recording, DflogError with every
    problem.
    """
    found: list[str] = []
    problems: list[tuple[str, str]] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            matches = sorted(str(p) for p in path.rglob("*.mcap"))
            if not matches:
                problems.append((item, f"directory {item} holds no .mcap recording"))
        elif path.is_file():
            matches = [item]
        elif glob.has_magic(item):
            matches = sorted(p for p in glob.glob(item, recursive=True) if Path(p).is_file())
            if not matches:
                problems.append((item, f"no recording matches {item!r}"))
        else:
            matches = []
            problems.append((item, f"{item}: no such file or directory"))
        found += [m for m in matches if m not in found]
    if not found:
        raise DflogError(f"no recording found ({'; '.join(message for _, message in problems)}): "
                         "expected .mcap files, directories holding them, or globs matching "
                         "them")
    return found, problems


def evaluate_grids(recording: str, environment: str, grids: Mapping[str, ProbabilityGrid],
                   blueprint: Blueprint, job: MetricsJob, step: int | None = None,
                   truth_by_frame: dict[GridFrame, np.ndarray] | None = None,
                   faces: np.ndarray | None = None) -> list[dict[str, object]]:
    """Tidy metric rows of ``grids`` against the blueprint; ``truth_by_frame`` caches the
    blueprint raster of each frame across calls (snapshots of one build share a frame);
    ``faces`` are the observable faces on the build's frame (``analysis.observable``), for the
    boundary scores."""
    rows: list[dict[str, object]] = []
    truth_by_frame = {} if truth_by_frame is None else truth_by_frame
    for name in job.grids:
        if name not in grids:
            raise DflogError(f"{recording}: no grid {name!r}; the build made "
                             f"{', '.join(sorted(grids))}")
        grid = grids[name]
        truth = truth_by_frame.get(grid.frame)
        if truth is None:
            truth = blueprint_on(blueprint, grid.frame)
            truth_by_frame[grid.frame] = truth
        values = blueprint_metrics(grid.prob, grid.known, truth, grid.frame.resolution,
                                   job.options,
                                   faces if faces is not None and faces.shape == truth.shape
                                   else None)
        for metric, value in values.items():
            row: dict[str, object] = {"recording": recording, "environment": environment,
                                      "grid": name, "metric": metric, "value": value}
            if step is not None:
                row["step"] = step
            rows.append(row)
    return rows


def evaluate_recording(job: MetricsJob) -> RecordingResult:
    """Build one recording's maps and measure them; never raises (a failure is in the result)."""
    result = RecordingResult(recording=job.recording)
    record_failure(_evaluate_into, job, result)
    return result


def record_failure(fill: Callable[[Any, Any], None], job: Any, result: Any) -> None:
    """``fill(job, result)``, a DflogError or a bug kept in ``result.failure`` instead of
    raised: one recording's failure must not stop the batch."""
    try:
        fill(job, result)
    except DflogError as error:
        result.failure = str(error)
    except Exception as error:  # a bug: keep where it happened
        where = traceback.extract_tb(error.__traceback__)[-1]
        result.failure = (f"{type(error).__name__}: {error} "
                          f"(at {Path(where.filename).name}:{where.lineno})")


def _evaluate_into(job: MetricsJob, result: RecordingResult) -> None:
    recording, blueprint, result.environment = open_scored(job.recording)
    options = dict(job.build_options)
    if not job.per_step:
        options["snapshot"] = "end"  # only the final grids are scored
    build = iter_build(recording, BuildConfig(**options))
    # A blueprint that cannot be put on the grid fails the recording before it is built.
    truths = {build.frame: blueprint_on(blueprint, build.frame)}
    faces = observable(truths[build.frame], build.frame, plan_views(build.plan)).faces
    skipped = build.report.skipped
    result.problems += [f"grid {name} not built ({skipped[name]})" for name in job.grids
                        if name in skipped]
    scored = replace(job, grids=tuple(name for name in job.grids if name not in skipped))
    baselines = tuple(name for name in scored.grids if name in BASELINE_GRIDS)
    for snapshot in build:  # the build always ends with a snapshot of its final state
        # the generator stands at this snapshot, so the LGMs give the baselines of this step
        grids = {**snapshot.grids, **build.grids(baselines)}
        if job.per_step:
            result.metrics += evaluate_grids(job.recording, result.environment, grids,
                                             blueprint, scored, step=snapshot.step,
                                             truth_by_frame=truths, faces=faces)
    if not job.per_step:
        result.metrics += evaluate_grids(job.recording, result.environment, grids, blueprint,
                                         scored, truth_by_frame=truths, faces=faces)
    blocks = blueprint.samples if job.sample_blocks is None else job.sample_blocks
    for block in blocks:
        try:
            result.table1 += table1_rows(job.recording, result.environment,
                                         grids[CONVENTIONAL_GRID].prob, grids[DF_GRID].prob,
                                         grids[DF_GRID].frame, [block], blueprint.frame,
                                         job.std_formula)
        except DflogError as error:
            result.problems.append(str(error))


def _local_results(jobs: Sequence[MetricsJob], evaluate: Evaluator, workers: int,
                   in_process: bool) -> Generator[tuple[int, RecordingResult], None, None]:
    if in_process:
        for index, job in enumerate(jobs):
            yield index, evaluate(job)
        return
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=spawn,
                             initializer=quiet_on_interrupt) as pool:
        futures = {pool.submit(evaluate, job): index for index, job in enumerate(jobs)}
        try:
            for future in as_completed(futures):
                index = futures[future]
                try:
                    yield index, future.result()
                except Exception as error:  # the worker died or the result did not pickle
                    yield index, RecordingResult(jobs[index].recording,
                                                 failure=f"{type(error).__name__}: {error}")
        except BaseException:  # Ctrl-C, SIGTERM: do not wait for the running builds
            for process in list(getattr(pool, "_processes", {}).values()):
                process.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def quiet_on_interrupt() -> None:
    """In a worker: Ctrl-C (sent to the whole process group) or SIGTERM ends it at once and
    silently; the parent reports the interruption once."""
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_, code=128 + number: os._exit(code))


def run_batch(jobs: Sequence[MetricsJob], workers: int = 1, cluster: str | None = None,
              evaluate: Evaluator = evaluate_recording, progress: bool = True,
              in_process: bool | None = None, step: Step = no_step) -> BatchResult:
    """Run ``evaluate`` on every job: here, on ``workers`` local processes, or on a cluster
    (connected before any job runs: an unreachable one is a DflogError).

    Every job's build configuration and Table 1 formula are checked first: a bad one is the
    same DflogError for every recording, so it stops the batch before any job runs.

    ``in_process`` (default: when there is one worker) runs the jobs in this process; False
    uses worker processes even for one worker (the benchmark's like-for-like baseline).

    Results are in job order whatever order they finish in, so every way of running gives the
    same tables. ``step()`` runs before the first job and after each result (``Step``).
    """
    return combine(run_jobs(jobs, workers, cluster, evaluate, progress, in_process, step))


def run_jobs(jobs: Sequence[MetricsJob], workers: int = 1, cluster: str | None = None,
             evaluate: Evaluator = evaluate_recording, progress: bool = True,
             in_process: bool | None = None, step: Step = no_step) -> list[RecordingResult]:
    """The engine of ``run_batch``: every job's result, in job order (``dflog study`` runs its
    own jobs and evaluator through it)."""
    if workers < 1:
        raise DflogError(f"--workers {workers}: expected at least 1")
    for options in {job.build_options for job in jobs}:
        check_config(BuildConfig(**dict(options)))
    for formula in {job.std_formula for job in jobs}:
        check_std_formula(formula)
    step()
    if cluster is not None:
        from analysis.cluster import cluster_results

        results_iter = cluster_results(cluster, jobs, evaluate)
    else:
        workers = min(workers, max(1, len(jobs)))
        results_iter = _local_results(jobs, evaluate, workers,
                                      workers == 1 if in_process is None else in_process)
    results: list[RecordingResult | None] = [None] * len(jobs)
    columns = (TextColumn("[progress.description]{task.description}"), BarColumn(),
               MofNCompleteColumn(), TimeElapsedColumn())
    console = Console(stderr=True)
    with Progress(*columns, console=console, disable=not (progress and console.is_terminal),
                  transient=True) as bar:
        task = bar.add_task("recordings", total=len(jobs))
        try:
            for index, result in results_iter:
                results[index] = result
                bar.advance(task)
                step()
        finally:  # a step that raised: the workers stop now, not when the generator is freed
            results_iter.close()
    return [result for result in results if result is not None]


def combine(results: Iterable[RecordingResult | None]) -> BatchResult:
    """One BatchResult from per-recording results, in the given order."""
    metric_rows: list[dict[str, object]] = []
    table_rows: list[dict[str, object]] = []
    problems: list[tuple[str, str]] = []
    succeeded = 0
    for result in results:
        if result is None:
            continue
        if result.failure is not None:
            problems.append((result.recording, result.failure))
            continue
        succeeded += 1
        metric_rows += result.metrics
        table_rows += result.table1
        problems += [(result.recording, message) for message in result.problems]
    return BatchResult(metrics_frame(metric_rows), table1_frame(table_rows), problems,
                       succeeded)


def metrics_frame(rows: Sequence[dict[str, object]]) -> pl.DataFrame:
    """Tidy metric rows as a DataFrame; a ``step`` column when the rows have one."""
    schema: dict[str, pl.DataType] = {"recording": pl.String, "environment": pl.String,
                                      "grid": pl.String, "metric": pl.String}
    if rows and "step" in rows[0]:
        schema["step"] = pl.Int64
    schema["value"] = pl.Float64
    return pl.DataFrame([{key: row[key] for key in schema} for row in rows], schema=schema,
                        orient="row")
