"""Synchronisation: SE(2) pose interpolation, mounts, track coverage and range classification."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest

from analysis.sync import (
    AFTER_TRACK,
    BEFORE_TRACK,
    ECHO,
    IN_GAP,
    INVALID,
    NO_ECHO,
    PLACED,
    TOO_CLOSE,
    PoseTrack,
    classify_ranges,
    scan_yaw_ramp,
)
from dflog.errors import RecordingError

MS = 1_000_000


def test_linear_interpolation_in_x_y_and_theta() -> None:
    track = PoseTrack(np.array([0, 100 * MS]), np.array([1.0, 3.0]), np.array([2.0, -2.0]),
                      np.array([0.0, 1.0]))
    placed = track.interpolate(np.array([25 * MS, 50 * MS]))
    np.testing.assert_allclose(placed.x, [1.5, 2.0])
    np.testing.assert_allclose(placed.y, [1.0, 0.0])
    np.testing.assert_allclose(placed.theta, [0.25, 0.5])
    assert placed.status.tolist() == [PLACED, PLACED]


def test_theta_takes_the_short_way_across_plus_minus_pi() -> None:
    # 3.0 rad to -3.0 rad is a turn of 2 pi - 6 = 0.28319 rad anticlockwise, through pi.
    track = PoseTrack(np.array([0, 4 * MS]), np.zeros(2), np.zeros(2), np.array([3.0, -3.0]))
    placed = track.interpolate(np.array([1 * MS, 3 * MS]))
    turn = 2 * math.pi - 6.0
    np.testing.assert_allclose(placed.theta, [3.0 + turn / 4, 3.0 + 3 * turn / 4 - 2 * math.pi])
    np.testing.assert_allclose(placed.theta, [3.070796, -3.070796], atol=1e-6)
    # and clockwise: -3.0 to 3.0 goes down through -pi
    back = PoseTrack(np.array([0, 4 * MS]), np.zeros(2), np.zeros(2), np.array([-3.0, 3.0]))
    np.testing.assert_allclose(back.interpolate(np.array([1 * MS])).theta, [-3.070796],
                               atol=1e-6)


def test_track_edges_and_gaps() -> None:
    # nominal period 10 ms (median), one 50 ms gap between 20 and 70 ms
    stamps = np.array([0, 10, 20, 70, 80]) * MS
    track = PoseTrack(stamps, np.arange(5.0), np.zeros(5), np.zeros(5))
    assert track.nominal_period_ns == 10 * MS
    assert track.max_gap_ns == 20 * MS
    assert track.gaps == 1
    times = np.array([-1, 0, 15 * MS, 20 * MS, 45 * MS, 70 * MS, 80 * MS, 80 * MS + 1])
    placed = track.interpolate(times)
    assert placed.status.tolist() == [BEFORE_TRACK, PLACED, PLACED, PLACED, IN_GAP, PLACED,
                                      PLACED, AFTER_TRACK]
    np.testing.assert_allclose(placed.x[1:4], [0.0, 1.5, 2.0])
    np.testing.assert_allclose(placed.x[5:7], [3.0, 4.0])
    # an explicit larger gap limit bridges the gap
    wide = PoseTrack(stamps, np.arange(5.0), np.zeros(5), np.zeros(5), max_gap_ns=60 * MS)
    gap = wide.interpolate(np.array([45 * MS]))
    assert gap.status.tolist() == [PLACED]
    np.testing.assert_allclose(gap.x, [2.5])


def test_unsorted_duplicated_and_nan_poses() -> None:
    stamps = np.array([20, 0, 10, 10, 30]) * MS
    x = np.array([2.0, 0.0, 1.0, 1.5, np.nan])
    track = PoseTrack(stamps, x, np.zeros(5), np.zeros(5))
    assert track.invalid_poses == 1
    assert track.stamp_ns.tolist() == [0, 10 * MS, 20 * MS]
    # the later of the two poses at 10 ms wins
    np.testing.assert_allclose(track.interpolate(np.array([10 * MS, 15 * MS])).x, [1.5, 1.75])


def test_single_pose_places_only_its_instant() -> None:
    track = PoseTrack(np.array([5 * MS]), np.array([1.0]), np.array([2.0]), np.array([0.5]))
    placed = track.interpolate(np.array([5 * MS, 6 * MS, 4 * MS]))
    assert placed.status.tolist() == [PLACED, AFTER_TRACK, BEFORE_TRACK]
    assert placed.x[0] == 1.0 and placed.theta[0] == 0.5


def test_no_valid_pose_is_an_error() -> None:
    with pytest.raises(RecordingError, match="no valid pose"):
        PoseTrack(np.array([0]), np.array([np.nan]), np.zeros(1), np.zeros(1))


def test_from_frame_reads_the_reader_columns() -> None:
    poses = pl.DataFrame({"stamp_ns": [0, 10 * MS], "log_time_ns": [1, 2], "frame_id": ["map"] * 2,
                          "x": [0.0, 1.0], "y": [0.0, 2.0], "theta": [0.0, 0.0]})
    track = PoseTrack.from_frame(poses)
    np.testing.assert_allclose(track.interpolate(np.array([5 * MS])).y, [1.0])


def test_classify_ranges() -> None:
    ranges = np.array([1.0, 0.05, 5.0, 6.0, np.nan, np.inf, -np.inf, 0.1], dtype=np.float32)
    codes = classify_ranges(ranges, 0.1, 5.0)
    assert codes.tolist() == [ECHO, TOO_CLOSE, NO_ECHO, NO_ECHO, INVALID, NO_ECHO, TOO_CLOSE,
                              ECHO]


def test_range_limits_survive_float32() -> None:
    # float32(0.02) = 0.0199999996 and float32(5.6) = 5.5999999: still at the limits
    ranges = np.array([0.02, 5.6, 0.0199, 5.599], dtype=np.float32)
    assert classify_ranges(ranges, 0.02, 5.6).tolist() == [ECHO, NO_ECHO, TOO_CLOSE, ECHO]


def test_scan_yaw_ramp_uses_mid_scan_pose_and_turn() -> None:
    # turning at 1 rad/s and moving at 1 m/s along x; a 20 ms scan starting at 10 ms
    stamps = np.arange(0, 101, 10) * MS
    track = PoseTrack(stamps, stamps / 1e9, np.zeros(stamps.size), stamps / 1e9)
    placed, turn = scan_yaw_ramp(track, np.array([10 * MS, 90 * MS]), np.array([20 * MS] * 2))
    np.testing.assert_allclose(placed.x[0], 0.020)
    np.testing.assert_allclose(placed.theta[0], 0.020)
    np.testing.assert_allclose(turn[0], 0.020)
    # the second scan ends 10 ms after the track: refused, for the end it overruns
    assert placed.status.tolist() == [PLACED, AFTER_TRACK]
