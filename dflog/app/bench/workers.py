"""What the batch benchmarks share: the shipped recordings as their input, and one run timed on a
pool of one spawned worker and on a pool of two. Both pools pay the same start-up (spawning,
imports, loading the compiled kernels), so the ratio of the two times is the parallel speed-up.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from dflog.world.environments import RECORDINGS


def shipped_recordings(benchmark: str) -> list[str]:
    """The shipped recordings, one per environment; RuntimeError naming ``benchmark`` (the
    metrics benchmark, ...) when there are none."""
    paths = sorted(str(path) for path in RECORDINGS.glob("env*/env*.mcap"))
    if not paths:
        raise RuntimeError(f"no sample recordings in {RECORDINGS.name}/env*/: {benchmark} needs "
                           "the shipped recordings")
    return paths


def one_and_two_workers(run: Callable[[int], object]) -> tuple[float, float]:
    """Wall seconds of ``run(workers)`` on one worker, then on two."""
    seconds = []
    for workers in (1, 2):
        started = time.perf_counter()
        run(workers)
        seconds.append(time.perf_counter() - started)
    return seconds[0], seconds[1]
