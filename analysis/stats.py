"""Paired statistics for comparing two map-making configurations on the same recordings.

For a metric and a pair (a, b) measured on the same n recordings, the paired differences are
d_i = a_i - b_i. ``paired_difference`` gives their mean, a 95% percentile-bootstrap interval of
that mean (resample the n recordings with replacement ``resamples`` times, the interval is the
2.5th and 97.5th percentiles of the resampled means, numpy's default linear interpolation) and
the win count: the recordings where a is better than b in the metric's sense (``METRIC_SENSE``:
+1 larger is better, -1 smaller is better), b better, and ties. A metric with no sense (0) has
no winner: every recording is counted a tie. Recordings where either value is NaN are left out
and counted. The resampling draws from ``numpy.random.default_rng(seed)``, so a seed fixes the
interval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dflog.errors import DflogError

DEFAULT_RESAMPLES = 10_000
DEFAULT_SEED = 0
CONFIDENCE = 0.95


@dataclass(frozen=True)
class PairedDifference:
    """The paired comparison of a and b on one metric."""

    n: int              # recordings with both values
    mean: float         # mean of a - b
    low: float          # 95% bootstrap interval of the mean
    high: float
    a_wins: int
    b_wins: int
    ties: int
    missing: int        # recordings left out for a NaN


def bootstrap_interval(values: np.ndarray, resamples: int = DEFAULT_RESAMPLES,
                       seed: int = DEFAULT_SEED,
                       confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of ``values`` (NaN, NaN when empty)."""
    values = np.asarray(values, np.float64).ravel()
    if resamples < 1:
        raise DflogError(f"bootstrap resamples {resamples!r}: expected at least 1")
    if not 0.0 < confidence < 1.0:
        raise DflogError(f"bootstrap confidence {confidence!r}: expected 0 < confidence < 1")
    if values.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, values.size, size=(resamples, values.size))
    means = values[picks].mean(axis=1)
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return float(low), float(high)


def paired_difference(a: np.ndarray, b: np.ndarray, sense: int,
                      resamples: int = DEFAULT_RESAMPLES,
                      seed: int = DEFAULT_SEED) -> PairedDifference:
    """The paired difference a - b over the same recordings (see the module docstring)."""
    a, b = np.asarray(a, np.float64).ravel(), np.asarray(b, np.float64).ravel()
    if a.shape != b.shape:
        raise DflogError(f"paired difference: {a.size} and {b.size} values, expected one per "
                         "recording for both")
    both = ~(np.isnan(a) | np.isnan(b))
    d = a[both] - b[both]
    low, high = bootstrap_interval(d, resamples, seed)
    better = np.sign(d) * sense
    a_wins, b_wins = int(np.sum(better > 0)), int(np.sum(better < 0))
    return PairedDifference(n=int(d.size), mean=float(d.mean()) if d.size else float("nan"),
                            low=low, high=high, a_wins=a_wins, b_wins=b_wins,
                            ties=int(d.size) - a_wins - b_wins,
                            missing=int(a.size - d.size))
