"""Benchmark of ``dflog metrics``: the same batch of recordings on one and on two workers.

The batch is the shipped sample recordings (recordings/env*/env*.mcap), each listed several times
so that the batch is long: the whole job (build, blueprint metrics, Table 1) runs on a pool of
one spawned worker and on a pool of two. Both pay the same start-up (spawning, imports, loading
the compiled kernels), so the ratio is the parallel speed-up of the batch.
"""

from __future__ import annotations

import time

from analysis.batch import run_batch
from analysis.jobs import MetricsJob
from dflog.world.environments import RECORDINGS


def sample_recordings() -> list[str]:
    """The shipped recordings, one per environment."""
    paths = sorted(str(path) for path in RECORDINGS.glob("env*/env*.mcap"))
    if not paths:
        raise RuntimeError(f"no sample recordings in {RECORDINGS.name}/env*/: the metrics "
                           "benchmark needs the shipped recordings")
    return paths


def _timed_batch(jobs: list[MetricsJob], workers: int) -> float:
    started = time.perf_counter()
    result = run_batch(jobs, workers=workers, progress=False, in_process=False)
    elapsed = time.perf_counter() - started
    if result.problems:
        raise RuntimeError(f"benchmark batch failed: {result.problems[0]}")
    return elapsed


def run(quick: bool) -> dict[str, float]:
    """Times of the batch on one and two workers, and their ratio."""
    recordings = sample_recordings()
    repeats = 1 if quick else 40
    jobs = [MetricsJob(path) for _ in range(repeats) for path in recordings]
    one = _timed_batch(jobs, 1)
    two = _timed_batch(jobs, 2)
    return {
        "metrics_batch_recordings": float(len(jobs)),
        "metrics_batch_1_worker_s": one,
        "metrics_batch_2_workers_s": two,
        "metrics_parallel_speedup_2_workers": one / two,
    }
