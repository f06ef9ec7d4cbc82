"""Paired statistics for comparing two map-making configurations on the same recordings.

The unit of evidence is the room. A study runs configurations a and b over recordings = rooms x
seeds; a seed changes only the simulated noise, the room explains most of the variance, so the
recordings of one room are not independent samples and n recordings are not n pieces of
evidence. ``clustered_difference`` is the comparison a study reports; ``paired_difference``
(recordings as independent samples) stays for the callers that had it and for comparison.

Rules of ``clustered_difference(a, b, rooms, sense, margin)``:

- Differences. d_i = a_i - b_i per recording; recordings where a or b is NaN are left out and
  counted (``missing``). A room whose every recording is left out is not in the comparison.
- Room means. D_r = the mean of d over room r's recordings. The headline ``mean`` is the mean
  of the room means: every room weighs the same whatever its seed count (a room with 5 seeds
  counts as much as a generated room with 1). ``recording_mean`` is the plain mean of d.
- Interval. ``low``, ``high``: a two-stage cluster bootstrap of ``mean``. Each of ``resamples``
  resamples draws n_rooms rooms with replacement and, within each drawn room, as many of its
  recordings as it has, with replacement; the resample's statistic is the mean over the drawn
  rooms of their drawn recordings' mean. The interval is the (1 - confidence)/2 and
  (1 + confidence)/2 percentiles of the statistics (numpy's default linear interpolation); the
  draws come from ``numpy.random.default_rng(seed)``, the rooms first, so a seed fixes the
  interval. ``recording_low``, ``recording_high`` are the naive percentile bootstrap over
  recordings (``bootstrap_interval``), for comparison only: it is too narrow when rooms differ.
- Test. ``p_value``: the two-sided one-sample t-test of the room means against 0 (df =
  n_rooms - 1). NaN when there are fewer than 2 rooms or every room mean is the same.
- Equivalence. At ``margin`` > 0, two one-sided t-tests (TOST) on the room means: H0 mean <=
  -margin and H0 mean >= +margin; ``tost_p`` is the larger one-sided p, ``equivalent`` is
  tost_p < alpha. NaN and False when margin is 0 or there are fewer than 2 rooms. When every
  room mean is the same (no spread) each one-sided p is its limit: 0 when the common mean lies
  strictly inside the margin on that side, else 1 (e.g. two configurations equal on every
  room are equivalent).
- Wins, per room (D_r) and per recording (d_i): a win for a when the difference is better than
  ``margin`` in the metric's sense (``METRIC_SENSE``: +1 larger is better, -1 smaller is better),
  i.e. sense * difference > margin; a win for b when sense * difference < -margin; else a tie.
  A metric with no sense (0) has no winner: everything is a tie. With margin 0 these are the
  recording win counts of ``paired_difference``.
- Several comparisons. ``holm`` gives the Holm-Bonferroni step-down adjusted p-values of a
  family of comparisons (e.g. every pair and metric of a study): with the m non-NaN p-values
  sorted p_(1) <= ... <= p_(m), p_(k) becomes max over j <= k of min(1, (m - j + 1) p_(j)).
  NaN entries stay NaN and are not counted in m. ``ClusteredDifference`` holds the unadjusted
  p; adjust across the family, then call ``verdict``.
- Verdict. ``verdict(diff, p_adjusted, alpha)``, checked in this order: "equivalent" when
  margin > 0 and the TOST p (unadjusted unless an adjusted one is given) < alpha: the
  difference is shown to lie within the margin, so it is a tie however consistently one side
  leads; "a better" when the cluster interval lies wholly on a's side of 0 in the metric's
  sense (low > 0 for sense +1, high < 0 for sense -1) and p_adjusted < alpha; "b better"
  likewise on b's side; otherwise "inconclusive". A metric with no sense is never "a better"
  or "b better".

``paired_difference(a, b, sense)`` treats the n recordings as independent: the mean of d, a
percentile-bootstrap interval of that mean (resample the n recordings with replacement
``resamples`` times; percentiles as above) and the recording win count with no margin.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dflog.errors import DflogError

DEFAULT_RESAMPLES = 10_000
DEFAULT_SEED = 0
CONFIDENCE = 0.95
ALPHA = 0.05
VERDICTS = ("a better", "b better", "equivalent", "inconclusive")
# Elements of the (resamples, rooms, seeds) draw made at once: bounds the cluster bootstrap's
# memory (about 100 MB of temporaries) when a study has many rooms with many seeds each.
_BLOCK_ELEMENTS = 2_000_000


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


@dataclass(frozen=True)
class ClusteredDifference:
    """The comparison of a and b on one metric with the room as the unit (module docstring).

    Everything but the ``recording_*`` fields and the recording win counts is over room means.
    ``p_value`` and ``tost_p`` are unadjusted; adjust across comparisons with ``holm`` and pass
    the result to ``verdict``."""

    n_recordings: int       # recordings with both values
    n_rooms: int            # rooms with at least one such recording
    missing: int            # recordings left out for a NaN
    mean: float             # mean of the room means of a - b (every room weighs the same)
    low: float              # cluster-bootstrap interval of ``mean`` (rooms, then seeds)
    high: float
    recording_mean: float   # plain mean of a - b over recordings
    recording_low: float    # naive bootstrap over recordings: for comparison only
    recording_high: float
    p_value: float          # two-sided t-test of the room means against 0 (unadjusted)
    sense: int              # the metric's sense: +1 larger is better, -1 smaller, 0 none
    margin: float           # the equivalence margin and the win threshold
    tost_p: float           # TOST p at ``margin`` on the room means (unadjusted)
    equivalent: bool        # margin > 0 and tost_p < alpha
    room_a_wins: int
    room_b_wins: int
    room_ties: int
    a_wins: int             # per recording, with the margin
    b_wins: int
    ties: int


def _wins(differences: np.ndarray, sense: int, margin: float) -> tuple[int, int, int]:
    """(a wins, b wins, ties): better than ``margin`` in the metric's sense wins."""
    if sense == 0:
        return 0, 0, int(differences.size)
    better = differences * sense
    a_wins, b_wins = int(np.sum(better > margin)), int(np.sum(better < -margin))
    return a_wins, b_wins, int(differences.size) - a_wins - b_wins


def _cluster_bootstrap(padded: np.ndarray, counts: np.ndarray, resamples: int, seed: int,
                       confidence: float) -> tuple[float, float]:
    """Two-stage percentile-bootstrap interval of the mean of room means.

    ``padded`` (rooms, max_seeds) holds each room's differences in its first ``counts[r]``
    columns. Rooms are drawn first, all at once, so with one recording per room the draws are
    those of ``bootstrap_interval`` with the same seed."""
    n_rooms, max_seeds = padded.shape
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, n_rooms, size=(resamples, n_rooms))
    statistics = np.empty(resamples)
    columns = np.arange(max_seeds)
    block = max(1, _BLOCK_ELEMENTS // (n_rooms * max_seeds))
    for start in range(0, resamples, block):
        rooms = picks[start:start + block]                         # (B, n_rooms)
        count = counts[rooms][..., None]                           # (B, n_rooms, 1)
        # Varied seed counts: a uniform draw scaled by the drawn room's count picks one of its
        # recordings; the draws past a room's count are padding and are masked out.
        uniform = rng.random((rooms.shape[0], n_rooms, max_seeds))
        seeds = np.minimum((uniform * count).astype(np.intp), count - 1)
        drawn = padded[rooms[..., None], seeds]
        room_means = np.where(columns < count, drawn, 0.0).sum(axis=2) / count[..., 0]
        statistics[start:start + block] = room_means.mean(axis=1)
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(statistics, [tail, 1.0 - tail])
    return float(low), float(high)


def _one_sided_p(t: float, df: int, upper: bool) -> float:
    """P(T >= t) (``upper``) or P(T <= t) for Student's t with ``df`` degrees of freedom."""
    from scipy import stats  # heavy: loaded only when a test is run

    return float(stats.t.sf(t, df) if upper else stats.t.cdf(t, df))


def clustered_difference(a: np.ndarray, b: np.ndarray, rooms: Sequence[str], sense: int,
                         margin: float = 0.0, resamples: int = DEFAULT_RESAMPLES,
                         seed: int = DEFAULT_SEED, confidence: float = CONFIDENCE,
                         alpha: float = ALPHA) -> ClusteredDifference:
    """The difference a - b with the room as the unit of evidence: room means, the mean of room
    means (each room weighs the same, whatever its seed count), a two-stage cluster-bootstrap
    interval, the t-test and TOST on the room means and win counts with ``margin``. ``a``, ``b``
    and ``rooms`` hold one value or label per recording. The rules are in the module
    docstring."""
    a, b = np.asarray(a, np.float64).ravel(), np.asarray(b, np.float64).ravel()
    labels = np.asarray([str(room) for room in rooms])
    if not a.shape == b.shape == labels.shape:
        raise DflogError(f"clustered difference: {a.size} and {b.size} values and "
                         f"{labels.size} room labels, expected one of each per recording")
    if sense not in (-1, 0, 1):
        raise DflogError(f"clustered difference: sense {sense!r}, expected -1, 0 or 1")
    if not (math.isfinite(margin) and margin >= 0.0):
        raise DflogError(f"clustered difference: margin {margin!r}, expected a finite "
                         "margin >= 0")
    if not 0.0 < alpha < 1.0:
        raise DflogError(f"clustered difference: alpha {alpha!r}, expected 0 < alpha < 1")
    # bootstrap_interval checks resamples and confidence; check them before any work too.
    if resamples < 1:
        raise DflogError(f"bootstrap resamples {resamples!r}: expected at least 1")
    if not 0.0 < confidence < 1.0:
        raise DflogError(f"bootstrap confidence {confidence!r}: expected 0 < confidence < 1")

    both = ~(np.isnan(a) | np.isnan(b))
    d, labels = a[both] - b[both], labels[both]
    names, room_of = np.unique(labels, return_inverse=True)
    n_rooms = int(names.size)
    counts = np.bincount(room_of, minlength=n_rooms)
    room_means = np.bincount(room_of, weights=d, minlength=n_rooms) / np.maximum(counts, 1)
    nan = float("nan")

    if n_rooms:
        # Each room's differences, in recording order, in the first counts[r] columns.
        order = np.argsort(room_of, kind="stable")
        column = np.arange(d.size) - np.repeat(np.cumsum(counts) - counts, counts)
        padded = np.zeros((n_rooms, int(counts.max())))
        padded[room_of[order], column] = d[order]
        low, high = _cluster_bootstrap(padded, counts, resamples, seed, confidence)
    else:
        low, high = nan, nan
    recording_low, recording_high = bootstrap_interval(d, resamples, seed, confidence)

    p_value, tost_p = nan, nan
    if n_rooms >= 2:
        df = n_rooms - 1
        centre = float(room_means.mean())
        se = float(room_means.std(ddof=1)) / math.sqrt(n_rooms)
        spread = bool(np.ptp(room_means) > 0.0) and se > 0.0
        if spread:
            p_value = min(1.0, 2.0 * _one_sided_p(abs(centre) / se, df, upper=True))
        if margin > 0.0:
            if spread:
                p_lower = _one_sided_p((centre + margin) / se, df, upper=True)
                p_upper = _one_sided_p((centre - margin) / se, df, upper=False)
            else:  # no spread: the limits of the one-sided p as the spread goes to 0
                p_lower = 0.0 if centre > -margin else 1.0
                p_upper = 0.0 if centre < margin else 1.0
            tost_p = max(p_lower, p_upper)

    room_a_wins, room_b_wins, room_ties = _wins(room_means, sense, margin)
    a_wins, b_wins, ties = _wins(d, sense, margin)
    return ClusteredDifference(
        n_recordings=int(d.size), n_rooms=n_rooms, missing=int(a.size - d.size),
        mean=float(room_means.mean()) if n_rooms else nan, low=low, high=high,
        recording_mean=float(d.mean()) if d.size else nan,
        recording_low=recording_low, recording_high=recording_high, p_value=p_value,
        sense=int(sense), margin=float(margin), tost_p=tost_p,
        equivalent=bool(margin > 0.0 and tost_p < alpha),
        room_a_wins=room_a_wins, room_b_wins=room_b_wins, room_ties=room_ties,
        a_wins=a_wins, b_wins=b_wins, ties=ties)


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm-Bonferroni step-down adjusted p-values, in the order given: monotone in the sorted
    p-values and capped at 1. NaN entries stay NaN and are not counted in m."""
    p = np.asarray(p_values, np.float64).ravel()
    adjusted = np.full(p.shape, np.nan)
    known = np.flatnonzero(~np.isnan(p))
    m = known.size
    if m == 0:
        return adjusted
    order = known[np.argsort(p[known], kind="stable")]
    scaled = (m - np.arange(m)) * p[order]
    # Step-down: a p-value is never adjusted below one smaller than it.
    adjusted[order] = np.minimum(1.0, np.maximum.accumulate(scaled))
    return adjusted


def verdict(diff: ClusteredDifference, p_adjusted: float, alpha: float = ALPHA,
            tost_adjusted: float | None = None) -> str:
    """One of ``VERDICTS`` for ``diff`` given its Holm-adjusted t-test p (module docstring).
    ``tost_adjusted``: an adjusted TOST p to use instead of ``diff.tost_p``."""
    if not 0.0 < alpha < 1.0:
        raise DflogError(f"verdict: alpha {alpha!r}, expected 0 < alpha < 1")
    tost_p = diff.tost_p if tost_adjusted is None else tost_adjusted
    if diff.margin > 0.0 and tost_p < alpha:
        return "equivalent"
    significant = p_adjusted < alpha  # False for NaN
    if significant and diff.sense != 0:
        if diff.low * diff.sense > 0.0 and diff.high * diff.sense > 0.0:
            return "a better"
        if diff.low * diff.sense < 0.0 and diff.high * diff.sense < 0.0:
            return "b better"
    return "inconclusive"
