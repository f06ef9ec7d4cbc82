"""Compiled inner loops of the local grid maps: Murphy's cone model (eq. 2-5) folded into the
log-odds Bayes update (eq. 8), one reading or one scan per call.

Hand-written rather than borrowed: no mapping library implements Murphy's model (OctoMap and
the ROS costmaps use a fixed hit/miss ray model), and a numpy version spends its time building
window-sized temporaries. Each kernel visits only the bounding box of what the reading can reach
and tests every cell centre there exactly:

- a cell centre at (dx, dy) from the sensor has range r = sqrt(dx^2 + dy^2) and bearing
  alpha = atan2(v, u), where (u, v) is (dx, dy) rotated into the sensor frame (alpha = 0 for a
  centre exactly at the sensor);
- it is touched when |alpha| <= beta and r <= min(s + tolerance, R) (closed cone).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def murphy_logit(r: float, abs_alpha: float, s: float, no_echo: bool, beta: float,
                 big_r: float, tol: float, max_occ: float, eps: float) -> float:
    """log(P / (1 - P)) of P(s|Occupied) of a touched cell (eq. 2-5), P clamped to [eps, 1-eps]."""
    belief = ((big_r - r) / big_r + (beta - abs_alpha) / beta) / 2.0
    # Region I (eq. 2) at the reading, Region II (eq. 4-5) before it.
    p = belief * max_occ if not no_echo and abs(r - s) <= tol else 1.0 - belief
    p = min(max(p, eps), 1.0 - eps)
    return math.log(p / (1.0 - p))


@njit(cache=True)
def _cell_span(lo: float, hi: float, origin: float, res: float, n: int) -> tuple[int, int]:
    """Indices [first, last] of the cells whose centres may lie in [lo, hi] (one cell of margin
    against rounding), clipped to the grid; first > last when none."""
    first = max(math.floor((lo - origin) / res - 0.5), 0)
    last = min(math.ceil((hi - origin) / res - 0.5), n - 1)
    return first, last


@njit(cache=True)
def cone_window(origin_x: float, origin_y: float, res: float, width: int, height: int,
                x: float, y: float, yaw: float, reach: float,
                beta: float) -> tuple[int, int, int, int]:
    """(col_first, col_last, row_first, row_last) of the cells around the bounding box of the
    sector of radius ``reach``: its apex, both arc ends and every axis direction inside it."""
    x_lo = x_hi = x
    y_lo = y_hi = y
    for k in range(6):
        if k < 2:
            a = yaw - beta if k == 0 else yaw + beta
        else:
            a = (k - 2) * (math.pi / 2.0)
            if abs((a - yaw + math.pi) % (2.0 * math.pi) - math.pi) > beta:
                continue
        px = x + reach * math.cos(a)
        py = y + reach * math.sin(a)
        x_lo, x_hi = min(x_lo, px), max(x_hi, px)
        y_lo, y_hi = min(y_lo, py), max(y_hi, py)
    c0, c1 = _cell_span(x_lo, x_hi, origin_x, res, width)
    r0, r1 = _cell_span(y_lo, y_hi, origin_y, res, height)
    return c0, c1, r0, r1


@njit(cache=True)
def cone_update(logodds: np.ndarray, updates: np.ndarray, origin_x: float, origin_y: float,
                res: float, x: float, y: float, yaw: float, s: float, beta: float,
                big_r: float, tol: float, max_occ: float, eps: float, clamp_lo: float,
                clamp_hi: float) -> int:
    """Add one sonar reading to the log-odds grid (eq. 8); returns the number of cells touched."""
    if not s >= 0.0:  # NaN, -inf or negative: invalid
        return 0
    no_echo = s >= big_r
    reach = big_r if no_echo else min(s + tol, big_r)
    c0, c1, r0, r1 = cone_window(origin_x, origin_y, res, logodds.shape[1], logodds.shape[0],
                                 x, y, yaw, reach, beta)
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    # A cheap pre-test, |v| <= u tan(beta) with slack, rejects most cells outside the cone before
    # the exact atan2 test.
    tan_beta = math.tan(beta) * (1.0 + 1e-9)
    touched = 0
    for row in range(r0, r1 + 1):
        dy = origin_y + (row + 0.5) * res - y
        for col in range(c0, c1 + 1):
            dx = origin_x + (col + 0.5) * res - x
            r = math.sqrt(dx * dx + dy * dy)
            if r > reach:
                continue
            u = dx * cos_yaw + dy * sin_yaw
            v = dy * cos_yaw - dx * sin_yaw
            if abs(v) > u * tan_beta + 1e-12:
                continue
            abs_alpha = abs(math.atan2(v, u))
            if abs_alpha > beta:
                continue
            value = logodds[row, col] + murphy_logit(r, abs_alpha, s, no_echo, beta, big_r, tol,
                                                     max_occ, eps)
            logodds[row, col] = min(max(value, clamp_lo), clamp_hi)
            updates[row, col] += 1
            touched += 1
    return touched


@njit(cache=True)
def scan_update(logodds: np.ndarray, updates: np.ndarray, origin_x: float, origin_y: float,
                res: float, x: float, y: float, yaw: float, angles: np.ndarray,
                ranges: np.ndarray, beta: float, big_r: float, tol: float, max_occ: float,
                eps: float, clamp_lo: float, clamp_hi: float) -> int:
    """Add one laser scan (beam angles ascending, sensor frame) to the log-odds grid (eq. 8):
    each cell gets the update of its nearest beam (ties to the lower index); NaN beams update
    nothing and +inf or >= R clears up to R. Returns the number of cells touched."""
    n = angles.shape[0]
    if n == 0:
        return 0
    # Bounding box of the beam endpoints and the sensor, widened by how far a cell centre can
    # stray sideways from its beam (r * beta at most).
    x_lo = x_hi = x
    y_lo = y_hi = y
    max_reach = 0.0
    for k in range(n):
        s = ranges[k]
        if not s >= 0.0:
            continue
        reach = big_r if s >= big_r else min(s + tol, big_r)
        max_reach = max(max_reach, reach)
        px = x + reach * math.cos(yaw + angles[k])
        py = y + reach * math.sin(yaw + angles[k])
        x_lo, x_hi = min(x_lo, px), max(x_hi, px)
        y_lo, y_hi = min(y_lo, py), max(y_hi, py)
    if max_reach == 0.0:
        return 0
    slack = max_reach * beta
    c0, c1 = _cell_span(x_lo - slack, x_hi + slack, origin_x, res, logodds.shape[1])
    r0, r1 = _cell_span(y_lo - slack, y_hi + slack, origin_y, res, logodds.shape[0])
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    first, last = angles[0], angles[n - 1]
    step = (last - first) / (n - 1) if n > 1 else 1.0
    touched = 0
    for row in range(r0, r1 + 1):
        dy = origin_y + (row + 0.5) * res - y
        for col in range(c0, c1 + 1):
            dx = origin_x + (col + 0.5) * res - x
            r = math.sqrt(dx * dx + dy * dy)
            if r > max_reach:
                continue
            u = dx * cos_yaw + dy * sin_yaw
            v = dy * cos_yaw - dx * sin_yaw
            theta = math.atan2(v, u)
            if theta < first - beta or theta > last + beta:
                continue
            # Nearest beam: a guess from the mean spacing, then a local search (the angular
            # distance is unimodal over ascending beams).
            k = min(max(round((theta - first) / step), 0), n - 1)
            while k + 1 < n and abs(theta - angles[k + 1]) < abs(theta - angles[k]):
                k += 1
            while k > 0 and abs(theta - angles[k - 1]) <= abs(theta - angles[k]):
                k -= 1
            s = ranges[k]
            if not s >= 0.0:
                continue
            no_echo = s >= big_r
            if r > (big_r if no_echo else min(s + tol, big_r)):
                continue
            abs_alpha = abs(theta - angles[k])
            if abs_alpha > beta:
                continue
            value = logodds[row, col] + murphy_logit(r, abs_alpha, s, no_echo, beta, big_r, tol,
                                                     max_occ, eps)
            logodds[row, col] = min(max(value, clamp_lo), clamp_hi)
            updates[row, col] += 1
            touched += 1
    return touched
