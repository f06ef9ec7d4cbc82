"""Benchmark of ``dflog metrics``: the same batch of recordings on one and on two workers.

The batch is the shipped sample recordings (recordings/env*/env*.mcap), each listed several times
so that the batch is long: the whole job (build, blueprint metrics, Table 1) runs on a pool of
one spawned worker and on a pool of two (``workers``).
"""

from __future__ import annotations

from analysis.batch import run_batch
from analysis.jobs import MetricsJob
from dflog.app.bench.workers import one_and_two_workers, shipped_recordings


def _batch(jobs: list[MetricsJob], workers: int) -> None:
    result = run_batch(jobs, workers=workers, progress=False, in_process=False)
    if result.problems:
        raise RuntimeError(f"benchmark batch failed: {result.problems[0]}")


def run(quick: bool) -> dict[str, float]:
    """Times of the batch on one and two workers, and their ratio."""
    recordings = shipped_recordings("the metrics benchmark")
    repeats = 1 if quick else 40
    jobs = [MetricsJob(path) for _ in range(repeats) for path in recordings]
    one, two = one_and_two_workers(lambda workers: _batch(jobs, workers))
    return {
        "metrics_batch_recordings": float(len(jobs)),
        "metrics_batch_1_worker_s": one,
        "metrics_batch_2_workers_s": two,
        "metrics_parallel_speedup_2_workers": one / two,
    }
