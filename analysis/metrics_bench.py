"""Benchmark of ``dflog metrics``: the same batch of recordings on one and on two workers.

The recordings are simulated once into a temporary folder (short drives through the shipped
environments, one seed each), then the whole batch (build, blueprint metrics, Table 1) runs on a
pool of one spawned worker and on a pool of two. Both pay the same start-up (spawning, imports,
JIT compilation), so the ratio is the parallel speed-up of the batch; the batch is long enough
that start-up is a small part of it.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from analysis.batch import MetricsJob, run_batch

ENVIRONMENTS = ("env1", "env2", "env3", "env4")


def _simulate_batch(folder: Path, count: int, duration_s: float) -> list[str]:
    from recorders.sim.session import simulate

    paths = []
    for index in range(count):
        environment = ENVIRONMENTS[index % len(ENVIRONMENTS)]
        path = folder / f"{environment}-{index:02d}.mcap"
        simulate(environment, path, seed=index + 1, duration=duration_s)
        paths.append(str(path))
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
    count, duration_s = (4, 10.0) if quick else (16, 20.0)
    with tempfile.TemporaryDirectory(prefix="dflog-metrics-bench-") as folder:
        jobs = [MetricsJob(path) for path in _simulate_batch(Path(folder), count, duration_s)]
        one = _timed_batch(jobs, 1)
        two = _timed_batch(jobs, 2)
    return {
        "metrics_batch_recordings": float(count),
        "metrics_batch_1_worker_s": one,
        "metrics_batch_2_workers_s": two,
        "metrics_parallel_speedup_2_workers": one / two,
    }
