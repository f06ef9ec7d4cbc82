"""Benchmark of ``dflog study``: one configuration (the default DF map) over the shipped rooms'
recordings, each listed several times, on a pool of one spawned worker and on a pool of two.
Every (configuration, recording) pair is one build of the recording's LGMs plus its metrics, so
``study_builds_per_s`` is builds of a shipped room per second inside a study on two workers;
both pools pay the same start-up, so the ratio is the parallel speed-up of the study.
"""

from __future__ import annotations

import time

from analysis.study import parse_spec, run_study
from dflog.world.environments import RECORDINGS

SPEC = {"study": {"name": "bench"}, "configuration": [{"name": "df"}],
        "recordings": {"files": ["unused.mcap"]}}


def _timed(recordings: list[str], workers: int) -> float:
    spec = parse_spec(SPEC, "bench")
    started = time.perf_counter()
    outcome = run_study(spec, recordings, workers=workers, progress=False, in_process=False)
    elapsed = time.perf_counter() - started
    if outcome.failures:
        raise RuntimeError(f"benchmark study failed: {outcome.failures[0]}")
    return elapsed


def run(quick: bool) -> dict[str, float]:
    """Builds per second on two workers, and the speed-up over one."""
    shipped = sorted(str(path) for path in RECORDINGS.glob("env*/env*.mcap"))
    if not shipped:
        raise RuntimeError(f"no sample recordings in {RECORDINGS.name}/env*/: the study "
                           "benchmark needs the shipped recordings")
    recordings = [path for _ in range(1 if quick else 20) for path in shipped]
    one = _timed(recordings, 1)
    two = _timed(recordings, 2)
    return {
        "study_builds": float(len(recordings)),
        "study_1_worker_s": one,
        "study_2_workers_s": two,
        "study_builds_per_s": len(recordings) / two,
        "study_parallel_speedup_2_workers": one / two,
    }
