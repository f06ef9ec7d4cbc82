"""Benchmark of ``dflog study``: one configuration (the default DF map) over the shipped rooms'
recordings, each listed several times, on a pool of one spawned worker and on a pool of two
(``workers``). Every (configuration, recording) pair is one build of the recording's LGMs plus
its metrics, so ``study_builds_per_s`` is builds of a shipped room per second inside a study on
two workers.
"""

from __future__ import annotations

from analysis.study import run_study
from analysis.study_spec import StudySpec, parse_spec
from dflog.app.bench.workers import one_and_two_workers, shipped_recordings

SPEC = {"study": {"name": "bench"}, "configuration": [{"name": "df"}],
        "recordings": {"files": ["unused.mcap"]}}


def _study(spec: StudySpec, recordings: list[str], workers: int) -> None:
    outcome = run_study(spec, recordings, workers=workers, progress=False, in_process=False)
    if outcome.failures:
        raise RuntimeError(f"benchmark study failed: {outcome.failures[0]}")


def run(quick: bool) -> dict[str, float]:
    """Builds per second on two workers, and the speed-up over one."""
    shipped = shipped_recordings("the study benchmark")
    recordings = [path for _ in range(1 if quick else 20) for path in shipped]
    spec = parse_spec(SPEC, "bench")
    one, two = one_and_two_workers(lambda workers: _study(spec, recordings, workers))
    return {
        "study_builds": float(len(recordings)),
        "study_1_worker_s": one,
        "study_2_workers_s": two,
        "study_builds_per_s": len(recordings) / two,
        "study_parallel_speedup_2_workers": one / two,
    }
