"""analysis.stats with the room as the unit: room means, the cluster bootstrap, the t and TOST
tests on room means, Holm, margins and the verdict, against numbers worked out by hand.
(The recording bootstrap and ``paired_difference`` are tested in test_study.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.stats import ClusteredDifference, clustered_difference, holm, verdict
from dflog.errors import DflogError


def t3_cdf(t: float) -> float:
    """Student's t CDF with 3 degrees of freedom in closed form: 1/2 + (θ + sin θ cos θ)/π with
    θ = atan(t / √3)."""
    theta = math.atan(t / math.sqrt(3.0))
    return 0.5 + (theta + math.sin(theta) * math.cos(theta)) / math.pi


def one_per_room(differences: list[float], **options: object) -> ClusteredDifference:
    """Room means given directly: one recording per room, b all zero."""
    a = np.array(differences)
    return clustered_difference(a, np.zeros_like(a), [f"r{i}" for i in range(a.size)],
                                **options)


def test_unbalanced_rooms_weigh_the_same() -> None:
    # Room A: differences 1 and 3 (mean 2); room B: 4. Mean of room means (2 + 4) / 2 = 3,
    # against (1 + 3 + 4) / 3 over recordings.
    diff = clustered_difference(np.array([1.0, 4.0, 3.0]), np.zeros(3), ["A", "B", "A"], sense=1)
    assert (diff.n_recordings, diff.n_rooms, diff.missing) == (3, 2, 0)
    assert diff.mean == pytest.approx(3.0)
    assert diff.recording_mean == pytest.approx(8.0 / 3.0)
    assert (diff.room_a_wins, diff.room_b_wins, diff.room_ties) == (2, 0, 0)
    assert (diff.a_wins, diff.b_wins, diff.ties) == (3, 0, 0)
    # Every resample's statistic is a mean of two room statistics each in [1, 4].
    assert 1.0 <= diff.low <= diff.mean <= diff.high <= 4.0


def test_t_test_on_room_means() -> None:
    # Room means 1, 2, 3 (room r2 from two recordings 1.5 and 2.5): mean 2, sd 1, t = 2√3 on
    # 2 df, whose two-sided p is 1 - t / √(2 + t²) = 1 - √(12/14).
    a = np.array([1.0, 1.5, 3.0, 2.5])
    diff = clustered_difference(a, np.zeros(4), ["r1", "r2", "r3", "r2"], sense=1)
    assert diff.mean == pytest.approx(2.0)
    assert diff.p_value == pytest.approx(1.0 - math.sqrt(12.0 / 14.0), rel=1e-9)
    # No test without two rooms or without spread between room means.
    assert math.isnan(one_per_room([0.5], sense=1).p_value)
    assert math.isnan(one_per_room([0.5, 0.5, 0.5], sense=1).p_value)


def test_tost_on_room_means() -> None:
    # Room means 0.001, -0.002, 0.0015, 0.0005: mean 0.00025, sum of squared deviations
    # 7.25e-6, sd √(7.25e-6 / 3), se sd / 2. The one-sided p against +0.01 is the larger.
    means = [0.001, -0.002, 0.0015, 0.0005]
    se = math.sqrt(7.25e-6 / 3.0) / 2.0
    p_lower = 1.0 - t3_cdf((0.00025 + 0.01) / se)
    p_upper = t3_cdf((0.00025 - 0.01) / se)
    diff = one_per_room(means, sense=1, margin=0.01)
    assert diff.mean == pytest.approx(0.00025)
    assert diff.tost_p == pytest.approx(max(p_lower, p_upper), rel=1e-6)
    assert diff.tost_p < 1e-3 and diff.equivalent
    # A margin the room means straddle is not equivalence; no margin, no TOST.
    wide = one_per_room(means, sense=1, margin=0.001)
    assert wide.tost_p > 0.05 and not wide.equivalent
    none = one_per_room(means, sense=1)
    assert math.isnan(none.tost_p) and not none.equivalent
    # Equal on every room: equivalent at any margin (the limit with no spread).
    same = one_per_room([0.0, 0.0, 0.0], sense=1, margin=0.01)
    assert same.tost_p == 0.0 and same.equivalent


def test_holm() -> None:
    # Sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1: 0.02, 0.03, 0.06, 0.04 -> 0.06 (step-down).
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    # NaN stays NaN and does not count in m; capped at 1.
    adjusted = holm([0.01, float("nan"), 0.4])
    assert adjusted[0] == pytest.approx(0.02) and math.isnan(adjusted[1])
    assert adjusted[2] == pytest.approx(0.4)
    assert holm([0.6, 0.7]) == pytest.approx([1.0, 1.0])
    assert holm([]).size == 0


def test_cluster_interval_counts_rooms_not_seeds() -> None:
    # Six rooms that differ, five seeds each that do not: 30 recordings but six pieces of
    # evidence. The recording bootstrap is about √5 too narrow.
    effects = [-1.0, 0.5, 2.0, 3.0, -0.5, 1.5]
    a = np.repeat(effects, 5)
    rooms = [f"room{i}" for i in range(6) for _ in range(5)]
    diff = clustered_difference(a, np.zeros(a.size), rooms, sense=1)
    assert diff.mean == pytest.approx(diff.recording_mean)
    assert diff.high - diff.low > 1.8 * (diff.recording_high - diff.recording_low)
    # One recording per room: the two bootstraps draw the same and agree.
    single = one_per_room(effects, sense=1)
    assert single.low == pytest.approx(single.recording_low, abs=1e-12)
    assert single.high == pytest.approx(single.recording_high, abs=1e-12)


def test_seed_noise_widens_the_interval_through_the_second_stage() -> None:
    # One room, seeds that differ: no room spread, so only the within-room draws move it.
    diff = clustered_difference(np.array([0.0, 1.0]), np.zeros(2), ["A", "A"], sense=1)
    assert (diff.low, diff.high) == (0.0, 1.0)
    assert math.isnan(diff.p_value)


def test_margin_makes_small_differences_ties() -> None:
    a = np.array([0.0008, -0.0005, 0.0009, 0.02, -0.03, 0.0002])
    rooms = ["A", "A", "B", "C", "D", "D"]
    diff = clustered_difference(a, np.zeros(6), rooms, sense=1, margin=0.01)
    # Room means A 0.00015, B 0.0009, C 0.02, D -0.01490.
    assert (diff.room_a_wins, diff.room_b_wins, diff.room_ties) == (1, 1, 2)
    assert (diff.a_wins, diff.b_wins, diff.ties) == (1, 1, 4)
    lower = clustered_difference(a, np.zeros(6), rooms, sense=-1, margin=0.01)
    assert (lower.room_a_wins, lower.room_b_wins, lower.a_wins, lower.b_wins) == (1, 1, 1, 1)
    tiny = one_per_room([0.0009, -0.0004, 0.0002], sense=1, margin=0.01)
    assert (tiny.room_a_wins, tiny.room_b_wins, tiny.room_ties) == (0, 0, 3)
    # With no sense nothing wins.
    nosense = clustered_difference(a, np.zeros(6), rooms, sense=0)
    assert (nosense.room_ties, nosense.ties, nosense.a_wins, nosense.b_wins) == (4, 6, 0, 0)


def test_seed_fixes_the_intervals() -> None:
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=12), rng.normal(size=12)
    rooms = ["A"] * 5 + ["B"] * 3 + ["C"] * 2 + ["D", "E"]
    options = {"sense": 1, "margin": 0.1, "resamples": 500}
    first = clustered_difference(a, b, rooms, seed=7, **options)
    assert clustered_difference(a, b, rooms, seed=7, **options) == first
    other = clustered_difference(a, b, rooms, seed=8, **options)
    assert (other.low, other.high) != (first.low, first.high)
    assert (other.mean, other.p_value) == (first.mean, first.p_value)


def test_nan_recordings_are_left_out_and_counted() -> None:
    a = np.array([1.0, np.nan, 3.0, 2.0, np.nan])
    b = np.array([0.0, 0.0, 0.0, np.nan, 0.0])
    diff = clustered_difference(a, b, ["A", "A", "B", "C", "C"], sense=1)
    # Room C loses both recordings and leaves the comparison.
    assert (diff.n_recordings, diff.n_rooms, diff.missing) == (2, 2, 3)
    assert diff.mean == pytest.approx(2.0)
    empty = clustered_difference(np.array([np.nan]), np.array([1.0]), ["A"], sense=1)
    assert (empty.n_recordings, empty.n_rooms, empty.missing) == (0, 0, 1)
    assert all(math.isnan(v) for v in (empty.mean, empty.low, empty.high, empty.p_value))
    assert verdict(empty, empty.p_value) == "inconclusive"


def test_bad_input_is_refused() -> None:
    with pytest.raises(DflogError, match="room labels"):
        clustered_difference(np.zeros(3), np.zeros(3), ["A", "B"], sense=1)
    with pytest.raises(DflogError, match="sense"):
        clustered_difference(np.zeros(2), np.zeros(2), ["A", "B"], sense=2)
    with pytest.raises(DflogError, match="margin"):
        clustered_difference(np.zeros(2), np.zeros(2), ["A", "B"], sense=1, margin=-0.1)


def test_verdict() -> None:
    effects = [0.8, 1.1, 0.9, 1.2, 1.0, 0.7]
    larger = one_per_room(effects, sense=1)
    assert larger.low > 0 and larger.p_value < 1e-3
    assert verdict(larger, larger.p_value) == "a better"
    # Adjustment that takes p past alpha leaves nothing shown.
    assert verdict(larger, 0.2) == "inconclusive"
    smaller = one_per_room(effects, sense=-1)  # e.g. Brier: a's larger values are worse
    assert verdict(smaller, smaller.p_value) == "b better"
    assert verdict(one_per_room(effects, sense=0), 1e-6) == "inconclusive"
    close = one_per_room([0.001, -0.002, 0.0015, 0.0005], sense=1, margin=0.01)
    assert verdict(close, close.p_value) == "equivalent"
    assert verdict(close, close.p_value, tost_adjusted=0.3) == "inconclusive"
    # A consistent lead smaller than the margin is a tie, not a win: equivalence comes first.
    small_lead = one_per_room([0.002, 0.003, 0.0025, 0.0035, 0.002], sense=1, margin=0.01)
    assert small_lead.low > 0 and small_lead.p_value < 0.05
    assert verdict(small_lead, small_lead.p_value) == "equivalent"
    straddling = one_per_room([1.0, -1.0, 0.5, -0.2], sense=1, margin=0.01)
    assert verdict(straddling, straddling.p_value) == "inconclusive"
