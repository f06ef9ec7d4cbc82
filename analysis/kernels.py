"""Compiled inner loops of the local grid maps: Murphy's cone model (eq. 2-5) folded into the
log-odds Bayes update (eq. 8), one sonar reading or one laser scan per call.

Hand-written rather than borrowed: no mapping library implements Murphy's model (OctoMap and the
ROS costmaps use a fixed hit/miss ray model), and a numpy version spends its time building
window-sized temporaries. How a cell centre is tested:

- a centre at (dx, dy) from the sensor is rotated into the sensor frame, (u, v); its range is
  r = sqrt(dx^2 + dy^2) and its bearing alpha = atan2(v, u) (0 for a centre at the sensor);
- a sonar reading s touches it when |alpha| <= beta and r <= min(s + tolerance, R) (a closed
  cone; up to R for a no echo); a laser cell is tested the same way against its nearest beam,
  with the beam's half-angle.

Each kernel first bounds what the reading can reach (the cone's bounding box; the box of the
scan's beam endpoints), then per row of that window the columns that may hold touched cells (a
superset, one cell of margin), packs those cells into flat arrays and runs the exact test and
the update over them in long branch-free loops that LLVM vectorises. For that, the arctangent
(``_atan2_abs``) and the logarithm (``log_in_place``) are evaluated here rather than by libm
calls, which do not vectorise, and ``error_model="numpy"`` drops Python's zero-division checks.
Both functions are accurate to a few units in the last place (tested against numpy), so the cell
set is the one the rules above define, up to centres within ~1e-15 rad or m of an edge.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from dflog.signals import signals_deferred
from dflog.world.se2 import wrap_angle

_wrap = njit(cache=True, inline="always")(wrap_angle)

_MANTISSA_BITS = 0x000FFFFFFFFFFFFF
_EXPONENT_ONE = 0x3FF0000000000000  # the bits of 1.0
_LN2 = 0.6931471805599453
_SQRT2 = 1.4142135623730951
# Cephes atan on [0, 0.66]: atan(x) = x + x z P(z) / Q(z), z = x^2.
_ATAN_P = (-8.750608600031904122785e-1, -1.615753718733365076637e1, -7.500855792314704667340e1,
           -1.228866684490136173410e2, -6.485021904942025371773e1)
_ATAN_Q = (2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2,
           4.853903996359136964868e2, 1.945506571482613964425e2)
_MOREBITS = 6.123233995736765886130e-17
# Beams whose axis _beam_axes takes from cos and sin: every one when unevenly spaced, else one in
# this many, the ones between rotated from it.
_AXIS_ANCHOR_EVERY = 64


class _SignalsDeferredOnLoad:
    """A kernel called from Python (not from another kernel) whose first call, where numba
    loads it from its cache or compiles it, holds SIGINT and SIGTERM back; every later call goes
    straight through.

    Loading runs Python code inside LLVM callbacks and finalizers, where an exception is only
    printed ("Exception ignored"): a Ctrl-C landing there was lost and the command ran to the
    end. While loading, a signal is only noted, and its own handler runs once the load is over
    (``dflog.signals``). A compiled call itself needs no guard: the signal is handled once it
    returns either way, so once loaded the module's name is the kernel itself, and a caller
    going through ``kernels.<name>`` pays no wrapper (half a microsecond of a sonar reading's
    fourteen)."""

    def __init__(self, kernel: Any) -> None:
        self.kernel = kernel
        self.__doc__ = kernel.__doc__
        self._loaded = False

    def __call__(self, *args: Any) -> Any:
        if self._loaded:
            return self.kernel(*args)
        with signals_deferred():
            result = self.kernel(*args)
            self._loaded = True  # before the noted signal is handed over: it may raise
            if globals().get(self.kernel.__name__) is self:
                globals()[self.kernel.__name__] = self.kernel
        return result


@njit(cache=True, error_model="numpy", inline="always")
def _atan2_abs(y: float, x: float) -> float:
    """atan2(y, x) for y >= 0, in [0, pi], without branches (Cephes' reduction and rational)."""
    ax = abs(x)
    big = max(y, ax)
    small = min(y, ax)
    # small / big > 0.66: atan(small / big) = pi/4 + atan((small - big) / (small + big)).
    upper = small > 0.66 * big
    numerator = small - big if upper else small
    denominator = small + big if upper else big
    t = numerator / denominator if denominator > 0.0 else 0.0
    z = t * t
    p = ((((_ATAN_P[0] * z + _ATAN_P[1]) * z + _ATAN_P[2]) * z + _ATAN_P[3]) * z + _ATAN_P[4])
    q = (((((z + _ATAN_Q[0]) * z + _ATAN_Q[1]) * z + _ATAN_Q[2]) * z + _ATAN_Q[3]) * z
         + _ATAN_Q[4])
    angle = t + t * z * p / q
    angle = (math.pi / 4 + (angle + 0.5 * _MOREBITS)) if upper else angle
    angle = (math.pi / 2 - angle) if y > ax else angle
    return (math.pi - angle) if x < 0.0 else angle


@njit(cache=True, error_model="numpy", inline="always")
def _odds(r: float, abs_alpha: float, s: float, big_r: float, half_over_r: float, beta: float,
          half_over_beta: float, tol: float, max_occ: float, eps: float,
          floor: bool) -> float:
    """P / (1 - P) of P(s|Occupied) of a touched cell (eq. 2-5), P clamped to [eps, 1 - eps];
    ``half_over_r`` = 1 / 2R, ``half_over_beta`` = 1 / 2 beta, s = inf for a no echo.
    ``floor``: Region II never gives occupied evidence (P(s|Occupied) <= 0.5)."""
    belief = (big_r - r) * half_over_r + (beta - abs_alpha) * half_over_beta
    # Region I (eq. 2) at the reading, Region II (eq. 4-5) before it.
    region_one = abs(r - s) <= tol
    p = belief * max_occ if region_one else 1.0 - belief
    p = min(p, 0.5) if floor and not region_one else p
    p = min(max(p, eps), 1.0 - eps)
    return p / (1.0 - p)


@njit(cache=True, error_model="numpy")
def log_in_place(values: np.ndarray, mantissa: np.ndarray) -> None:
    """values[i] = log(values[i]) for positive finite values; ``mantissa`` is scratch of the
    same size.

    Splits off the binary exponent through the bits and sums the atanh series of the mantissa m
    in [sqrt(2)/2, sqrt(2)]: log m = 2 atanh(s), s = (m - 1)/(m + 1), |s| < 0.172, 11 terms."""
    n = values.size
    value_bits = values.view(np.int64)
    mantissa_bits = mantissa.view(np.int64)
    for i in range(n):
        mantissa_bits[i] = (value_bits[i] & _MANTISSA_BITS) | _EXPONENT_ONE
    for i in range(n):
        exponent = float((value_bits[i] >> 52) - 1023)
        m = mantissa[i]
        halve = m > _SQRT2
        m = m * 0.5 if halve else m
        exponent = exponent + 1.0 if halve else exponent
        s = (m - 1.0) / (m + 1.0)
        z = s * s
        series = (((((((((((2.0 / 21) * z + 2.0 / 19) * z + 2.0 / 17) * z + 2.0 / 15) * z
                        + 2.0 / 13) * z + 2.0 / 11) * z + 2.0 / 9) * z + 2.0 / 7) * z
                     + 2.0 / 5) * z + 2.0 / 3) * z + 2.0)
        values[i] = exponent * _LN2 + s * series


@njit(cache=True, error_model="numpy")
def _cell_span(lo: float, hi: float, origin: float, res: float, n: int) -> tuple[int, int]:
    """Indices [first, last] of the cells whose centres may lie in [lo, hi] (one cell of margin
    against rounding), clipped to the grid; first > last when none."""
    first = max(math.floor((lo - origin) / res - 0.5), 0)
    last = min(math.ceil((hi - origin) / res - 0.5), n - 1)
    return first, last


@njit(cache=True, error_model="numpy")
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
            if abs(_wrap(a - yaw)) > beta:
                continue
        px = x + reach * math.cos(a)
        py = y + reach * math.sin(a)
        x_lo, x_hi = min(x_lo, px), max(x_hi, px)
        y_lo, y_hi = min(y_lo, py), max(y_hi, py)
    c0, c1 = _cell_span(x_lo, x_hi, origin_x, res, width)
    r0, r1 = _cell_span(y_lo, y_hi, origin_y, res, height)
    return c0, c1, r0, r1


@njit(cache=True, error_model="numpy")
def _half_plane_bound(coef: float, rhs: float, lo: float, hi: float) -> tuple[float, float]:
    """Narrow [lo, hi] by coef * dx >= rhs (skipped when coef is ~0: the span stays a superset)."""
    if coef > 1e-9:
        lo = max(lo, rhs / coef)
    elif coef < -1e-9:
        hi = min(hi, rhs / coef)
    return lo, hi


@njit(cache=True, error_model="numpy")
def _apply_logodds(logodds: np.ndarray, updates: np.ndarray, cells: np.ndarray,
                   values: np.ndarray, touched: np.ndarray, clamp_lo: float,
                   clamp_hi: float) -> int:
    """Add the log-likelihoods ``values`` (eq. 8) to the cells of flat indices ``cells``, clamp,
    count the touches; returns the number of cells touched."""
    flat_logodds, flat_updates = logodds.reshape(-1), updates.reshape(-1)
    total = 0
    for i in range(cells.size):
        cell = cells[i]
        flat_logodds[cell] = min(max(flat_logodds[cell] + values[i], clamp_lo), clamp_hi)
        hit = int(touched[i])
        flat_updates[cell] += hit
        total += hit
    return total


@njit(cache=True, error_model="numpy")
def _pack(segments: np.ndarray, count: int, width: int, origin_x: float, origin_y: float,
          res: float, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """The flat index and (dx, dy) from the sensor of every cell centre of the first ``count``
    ``segments`` (row, col_first, col_last) of a grid ``width`` cells wide, packed one after
    another: the heavy loops then run over one long array instead of many short rows. The
    offsets are rows 0 and 1 of a float array [5, cells]; rows 2 to 4 are the scoring's scratch,
    made in the same allocation (each one cost about 0.2 us)."""
    total = 0
    for j in range(count):
        total += segments[j, 2] - segments[j, 1] + 1
    cells = np.empty(total, np.int64)
    floats = np.empty((5, total))
    dxs, dys = floats[0], floats[1]
    at = 0
    for j in range(count):
        row, first, last = segments[j, 0], segments[j, 1], segments[j, 2]
        dy = origin_y + (row + 0.5) * res - y
        for i in range(last - first + 1):
            cells[at + i] = row * width + first + i
            dxs[at + i] = origin_x + (first + i + 0.5) * res - x
            dys[at + i] = dy
        at += last - first + 1
    return cells, floats


@njit(cache=True, error_model="numpy", inline="always")
def _polar(dx: float, dy: float, cos_yaw: float, sin_yaw: float) -> tuple[float, float]:
    """Range and signed bearing, in the sensor frame, of a cell centre at (dx, dy) from it."""
    u = dx * cos_yaw + dy * sin_yaw
    v = dy * cos_yaw - dx * sin_yaw
    theta = _atan2_abs(abs(v), u)
    return math.sqrt(dx * dx + dy * dy), (-theta if v < 0.0 else theta)


@_SignalsDeferredOnLoad
@njit(cache=True, error_model="numpy")
def cone_update(logodds: np.ndarray, updates: np.ndarray, grid: np.ndarray, x: float, y: float,
                yaw: float, s: float, model: np.ndarray) -> int:
    """Add one sonar reading to the log-odds grid (eq. 8); returns the number of cells touched,
    -1 for a pose that is not finite (nothing touched).

    ``grid`` = (origin_x, origin_y, resolution, clamp_lo, clamp_hi) of the grid
    (``LogOddsGrid``), ``model`` = (beta, R, tolerance, max_occupied, epsilon, no_echo_reach,
    floor) of the cone (``ConeModel.kernel_parameters``): two arrays rather than twelve
    scalars, as numba's dispatch costs per argument (2 us a reading for twenty). A no echo
    (s >= R) clears the cone up to ``no_echo_reach`` (0: touches nothing) with free evidence
    only; ``floor`` (1.0) keeps the echoes' Region II free too."""
    origin_x, origin_y, res, clamp_lo, clamp_hi = grid[0], grid[1], grid[2], grid[3], grid[4]
    beta, big_r, tol, max_occ, eps = model[0], model[1], model[2], model[3], model[4]
    no_echo_reach, floor = model[5], model[6] != 0.0
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
        return -1
    if not s >= 0.0:  # NaN, -inf or negative: invalid
        return 0
    no_echo = s >= big_r
    reach = min(no_echo_reach, big_r) if no_echo else min(s + tol, big_r)
    if not reach > 0.0:
        return 0
    floor = floor or no_echo
    c0, c1, r0, r1 = cone_window(origin_x, origin_y, res, logodds.shape[1], logodds.shape[0],
                                 x, y, yaw, reach, beta)
    if c0 > c1 or r0 > r1:
        return 0
    echo = math.inf if no_echo else s  # no Region I for a no echo
    half_over_r, half_over_beta = 0.5 / big_r, 0.5 / beta
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    # Per row, the columns that may hold the cone: the disc of reach and the two half-planes of
    # the cone's sides (a superset; every cell is then tested exactly).
    left_x, left_y = math.cos(yaw + beta), math.sin(yaw + beta)
    right_x, right_y = math.cos(yaw - beta), math.sin(yaw - beta)
    segments = np.empty((r1 - r0 + 1, 3), np.int64)
    for j in range(r1 - r0 + 1):
        dy = origin_y + (r0 + j + 0.5) * res - y
        half = math.sqrt(max(reach * reach - dy * dy, 0.0))
        lo, hi = _half_plane_bound(left_y, left_x * dy, -half, half)
        lo, hi = _half_plane_bound(-right_y, -right_x * dy, lo, hi)
        first, last = _cell_span(x + lo, x + hi, origin_x, res, logodds.shape[1])
        first, last = max(first, c0), min(last, c1)
        segments[j, 0], segments[j, 1], segments[j, 2] = r0 + j, first, max(last, first - 1)
    cells, floats = _pack(segments, r1 - r0 + 1, logodds.shape[1], origin_x, origin_y, res, x, y)
    at = cells.size
    dxs, dys, odds, touched, mantissa = floats[0], floats[1], floats[2], floats[3], floats[4]
    for i in range(at):
        r, theta = _polar(dxs[i], dys[i], cos_yaw, sin_yaw)
        abs_alpha = abs(theta)
        inside = (abs_alpha <= beta) & (r <= reach)
        odds_i = _odds(r, abs_alpha, echo, big_r, half_over_r, beta, half_over_beta, tol,
                       max_occ, eps, floor)
        touched[i] = 1.0 if inside else 0.0
        odds[i] = odds_i if inside else 1.0  # log 1 = 0: no change
    log_in_place(odds, mantissa)
    return _apply_logodds(logodds, updates, cells, odds, touched, clamp_lo, clamp_hi)


@njit(cache=True, error_model="numpy", inline="always")
def _nearest_beam(theta: float, guess: int, angles: np.ndarray) -> int:
    """argmin_k |theta - angles[k]| (ties to the lower index) from a guess: the angular distance
    is unimodal over ascending beams, so walk down to its minimum."""
    k, n = guess, angles.shape[0]
    while k + 1 < n and abs(theta - angles[k + 1]) < abs(theta - angles[k]):
        k += 1
    while k > 0 and abs(theta - angles[k - 1]) <= abs(theta - angles[k]):
        k -= 1
    return k


@njit(cache=True, error_model="numpy")
def _scan_segments(c0: int, c1: int, r0: int, r1: int, origin_x: float, origin_y: float,
                   res: float, x: float, y: float, right: float, left: float,
                   max_reach: float) -> tuple[np.ndarray, int]:
    """The (row, col_first, col_last) segments of the window that may hold cells the scan
    touches, and their number: per row, the columns inside the disc of the longest reach and
    inside the field of view, the wedge from ``right`` to ``left`` (map-frame directions). A wedge
    under half a turn is kept like the sonar's cone; over half a turn, the blind wedge behind
    the sensor is cut out (one cell inside its edges, so that only surely blind cells go)."""
    width = left - right
    right_x, right_y, left_x, left_y = math.cos(right), math.sin(right), math.cos(left), \
        math.sin(left)
    segments = np.empty((2 * (r1 - r0 + 1), 3), np.int64)
    count = 0
    for j in range(r1 - r0 + 1):
        row = r0 + j
        dy = origin_y + (row + 0.5) * res - y
        half = math.sqrt(max(max_reach * max_reach - dy * dy, 0.0))
        lo, hi = -half, half
        if width < math.pi:
            lo, hi = _half_plane_bound(left_y, left_x * dy, lo, hi)
            lo, hi = _half_plane_bound(-right_y, -right_x * dy, lo, hi)
        first, last = _cell_span(x + lo, x + hi, origin_x, res, c1 + 1)
        first = max(first, c0)
        blind_first, blind_last = last + 1, last  # none
        if math.pi <= width < 2.0 * math.pi and abs(left_y) > 1e-9 and abs(right_y) > 1e-9:
            # Blind: cross(left, p) >= 0 and cross(p, right) >= 0.
            blind_lo, blind_hi = _half_plane_bound(-left_y, -left_x * dy, lo - res, hi + res)
            blind_lo, blind_hi = _half_plane_bound(right_y, right_x * dy, blind_lo, blind_hi)
            blind_first = math.ceil((x + blind_lo + res - origin_x) / res - 0.5)
            blind_last = math.floor((x + blind_hi - res - origin_x) / res - 0.5)
            if blind_first > blind_last:
                blind_first, blind_last = last + 1, last  # the row misses the blind wedge
        for seg_first, seg_last in ((first, min(last, blind_first - 1)),
                                    (max(first, blind_last + 1), last)):
            if seg_first <= seg_last:
                segments[count, 0], segments[count, 1], segments[count, 2] = (row, seg_first,
                                                                              seg_last)
                count += 1
            if blind_first > blind_last:
                break  # nothing cut out: one segment
    return segments, count


# Angular slack (rad) of the reach polygon's sector edges (``_reach_segments``): far above the
# beam axes' and the bearings' rounding (1e-12), far below a cell at any range.
_SECTOR_SLACK = 1e-7
# Row crossings of the reach polygon past which it cannot pay (a room's scan crosses a row 2 to
# 6 times; a ragged one, every beam a different wall, crosses it hundreds of times).
_CROSSINGS_PER_ROW = 16


@njit(cache=True, error_model="numpy")
def _row_crossings(vx: np.ndarray, vy: np.ndarray, level: np.ndarray, r0: int, rows: int,
                   origin_y: float, res: float, at: np.ndarray, crossings: np.ndarray) -> None:
    """Where the closed polygon (vx, vy) crosses the centre lines of rows r0 .. r0 + rows - 1:
    an edge crosses row j when j lies in (min, max] of its end points' ``level`` (the floor of
    their y in rows, less the centres' half), which counts each line an even number of times
    around the polygon. With an empty ``crossings``, count them into ``at`` (per row); else
    write each row's x from ``at`` (its first slot) on."""
    m = vx.shape[0]
    for e in range(m):
        b = e + 1 if e + 1 < m else 0
        la, lb = level[e], level[b]
        if la == lb:  # most edges: a chord shorter than a cell
            continue
        first, last = max(min(la, lb) + 1, r0), min(max(la, lb), r0 + rows - 1)
        ax, ay, bx, by = vx[e], vy[e], vx[b], vy[b]
        for row in range(first, last + 1):
            if crossings.shape[0] == 0:
                at[row - r0] += 1
            else:
                cy = origin_y + (row + 0.5) * res
                crossings[at[row - r0]] = ax + (cy - ay) * (bx - ax) / (by - ay)
                at[row - r0] += 1


@njit(cache=True, error_model="numpy")
def _reach_segments(c0: int, c1: int, r0: int, r1: int, origin_x: float, origin_y: float,
                    res: float, x: float, y: float, angles: np.ndarray, beta: float,
                    reach: np.ndarray, axis_x: np.ndarray, axis_y: np.ndarray,
                    ) -> tuple[np.ndarray, int]:
    """For evenly spaced beams, the (row, col_first, col_last) segments of the cells whose
    centres lie inside the reach polygon, and their number (-1: no polygon, take the window).

    The polygon is star-shaped around the sensor: each beam's sector (out to half the spacing
    either side, the outer two to max(beta, half the spacing)) closed by a chord at its reach
    plus a cell, pushed out by 1 / cos of the sector's half-width so that the chord never cuts
    the disc of that radius. Where two sectors meet, the one that reaches farther extends
    ``_SECTOR_SLACK`` past the bisector, so that a cell on it, whichever beam its rounded bearing
    picks, lies inside. Every cell the scan touches has its centre within its nearest beam's
    reach and sector, so the cells inside are a superset of the touched ones, smaller than the
    window's disc wherever the beams end short of the longest (the scoring's exact tests then
    decide, cell by cell)."""
    n = angles.shape[0]
    half = (angles[n - 1] - angles[0]) / (n - 1) / 2.0 if n > 1 else beta
    outer = max(beta, half)
    eps = _SECTOR_SLACK
    none = np.empty((0, 3), np.int64)
    if (angles[n - 1] - angles[0]) + 2.0 * (outer + eps) > 2.0 * math.pi - 0.01 or (
            max(half, outer) + eps > math.pi / 4):
        return none, -1
    # A cell centre at the sensor has bearing 0 whatever the field of view (``_polar``), and
    # one a hair from it has a bearing the polygon's apex cannot bound: the window then.
    near_x = origin_x + (math.floor((x - origin_x) / res) + 0.5) * res - x
    near_y = origin_y + (math.floor((y - origin_y) / res) + 0.5) * res - y
    if abs(near_x) < 1e-6 and abs(near_y) < 1e-6:
        return none, -1
    inner_cos, outer_cos = math.cos(half + eps), math.cos((half + outer) / 2.0 + eps)
    rot_cos = (math.cos(half - eps), math.cos(half + eps), math.cos(outer + eps))
    rot_sin = (math.sin(half - eps), math.sin(half + eps), math.sin(outer + eps))
    vx, vy = np.empty(2 * n + 1), np.empty(2 * n + 1)
    level = np.empty(2 * n + 1, np.int64)
    vx[0], vy[0] = x, y
    for k in range(n):
        radius = max(reach[k], 0.0) + res
        # the lower edge passes the bisector when this sector reaches farther, the upper one
        # when it reaches as far or farther: angles only ever increase around the polygon
        below = max(reach[k - 1], 0.0) + res if k > 0 else 0.0
        above = max(reach[k + 1], 0.0) + res if k + 1 < n else 0.0
        lower = 2 if k == 0 else (1 if radius > below else 0)
        upper = 2 if k == n - 1 else (1 if radius >= above else 0)
        far = radius / (outer_cos if k == 0 or k == n - 1 else inner_cos)
        c, s = axis_x[k], axis_y[k]
        cl, sl, cu, su = rot_cos[lower], rot_sin[lower], rot_cos[upper], rot_sin[upper]
        vx[2 * k + 1] = x + far * (c * cl + s * sl)
        vy[2 * k + 1] = y + far * (s * cl - c * sl)
        vx[2 * k + 2] = x + far * (c * cu - s * su)
        vy[2 * k + 2] = y + far * (s * cu + c * su)
    for v in range(2 * n + 1):
        level[v] = math.floor((vy[v] - origin_y) / res - 0.5)
    rows = r1 - r0 + 1
    starts = np.zeros(rows + 1, np.int64)
    _row_crossings(vx, vy, level, r0, rows, origin_y, res, starts[1:], np.empty(0))
    for j in range(rows):
        starts[j + 1] += starts[j]
    if starts[rows] > _CROSSINGS_PER_ROW * rows:  # a ragged scan: no saving, the window then
        return none, -1
    crossings = np.empty(starts[rows])
    _row_crossings(vx, vy, level, r0, rows, origin_y, res, starts[:rows].copy(), crossings)
    segments = np.empty((starts[rows] // 2 + 1, 3), np.int64)
    count = 0
    for j in range(rows):
        a, b = starts[j], starts[j + 1]
        for i in range(a + 1, b):  # insertion sort: a row has a few crossings
            value, at = crossings[i], i
            while at > a and crossings[at - 1] > value:
                crossings[at] = crossings[at - 1]
                at -= 1
            crossings[at] = value
        for i in range(a, b - 1, 2):
            first = max(math.ceil((crossings[i] - origin_x) / res - 0.5), c0)
            last = min(math.floor((crossings[i + 1] - origin_x) / res - 0.5), c1)
            if first <= last:
                segments[count, 0], segments[count, 1], segments[count, 2] = r0 + j, first, last
                count += 1
    return segments, count


@njit(cache=True, error_model="numpy")
def _angle_layout(angles: np.ndarray) -> int:
    """1 when the (non-empty) beam angles are evenly spaced (to 1e-12 rad), 0 when merely
    ascending; -1 when not strictly ascending, -2 when they leave [-pi, pi]."""
    n = angles.shape[0]
    first_angle = angles[0]
    step = (angles[n - 1] - first_angle) / (n - 1) if n > 1 else 1.0
    uniform = True
    for k in range(n):
        if k > 0 and not angles[k] > angles[k - 1]:
            return -1
        uniform &= abs(angles[k] - (first_angle + k * step)) <= 1e-12
    if not (first_angle >= -math.pi and angles[n - 1] <= math.pi):
        return -2
    return 1 if uniform else 0


@njit(cache=True, error_model="numpy", inline="always")
def _scan_beams(angles: np.ndarray, ranges: np.ndarray, yaw: float, big_r: float, tol: float,
                no_return_reach: float, neighbours: bool,
                ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A scan's beams checked and measured: (status, reach, echo, axis_x, axis_y) with status 2
    for evenly spaced angles, 1 for merely ascending ones, 0 for no beams, -1 or -2 for bad
    angles (``_angle_layout``); per beam how far it reaches and its echo (``_beam_reach``) and
    its axis in the map frame (``_beam_axes``, the only trigonometry per beam)."""
    none = np.empty(0)
    if angles.shape[0] == 0:
        return 0, none, none, none, none
    layout = _angle_layout(angles)
    if layout < 0:
        return layout, none, none, none, none
    reach, echo = _beam_reach(ranges, big_r, tol, no_return_reach, neighbours)
    axis_x, axis_y = _beam_axes(angles, yaw, layout == 1)
    return layout + 1, reach, echo, axis_x, axis_y


@njit(cache=True, error_model="numpy")
def _beam_reach(ranges: np.ndarray, big_r: float, tol: float, no_return_reach: float,
                neighbours: bool) -> tuple[np.ndarray, np.ndarray]:
    """Per beam: how far it reaches (-1: touches nothing) and the range of its echo (inf: no
    return). A no-return beam reaches ``no_return_reach`` (free evidence only), and with
    ``neighbours`` only when both neighbouring beams had no return either."""
    n = ranges.shape[0]
    reach, echo = np.empty(n), np.empty(n)
    for k in range(n):
        s = ranges[k]
        echo[k] = math.inf if s >= big_r else s
        reach[k] = -1.0 if not s >= 0.0 else (min(no_return_reach, big_r) if s >= big_r
                                              else min(s + tol, big_r))
        if s >= big_r and neighbours and ((k > 0 and not ranges[k - 1] >= big_r)
                                          or (k + 1 < n and not ranges[k + 1] >= big_r)):
            reach[k] = -1.0
        if not reach[k] > 0.0:
            reach[k] = -1.0
    return reach, echo


@njit(cache=True, error_model="numpy", inline="always")
def _endpoint_box(x: float, y: float, axis_x: np.ndarray, axis_y: np.ndarray,
                  reach: np.ndarray) -> tuple[float, float, float, float, float]:
    """(x_lo, x_hi, y_lo, y_hi) of the sensor at (x, y) and the end points of the beams (axes
    ``axis_x``, ``axis_y``) that reach (``reach`` > 0), and the longest reach (0 when none
    does)."""
    x_lo = x_hi = x
    y_lo = y_hi = y
    max_reach = 0.0
    for k in range(reach.shape[0]):
        if reach[k] > 0.0:
            max_reach = max(max_reach, reach[k])
            px = x + reach[k] * axis_x[k]
            py = y + reach[k] * axis_y[k]
            x_lo, x_hi, y_lo, y_hi = min(x_lo, px), max(x_hi, px), min(y_lo, py), max(y_hi, py)
    return x_lo, x_hi, y_lo, y_hi, max_reach


@njit(cache=True, error_model="numpy", inline="always")
def _score_cells(logodds: np.ndarray, updates: np.ndarray, cells: np.ndarray, dxs: np.ndarray,
                 dys: np.ndarray, odds: np.ndarray, touched: np.ndarray, mantissa: np.ndarray,
                 beam: np.ndarray, at: int, yaw: float, angles: np.ndarray, uniform: bool,
                 reach: np.ndarray, echo: np.ndarray, axis_x: np.ndarray, axis_y: np.ndarray,
                 beta: float, big_r: float, tol: float, max_occ: float, eps: float,
                 clamp_lo: float, clamp_hi: float, on_axis: bool, axis_halfwidth: float) -> int:
    """The update of a scan's first ``at`` packed cells (offsets ``dxs``, ``dys`` from the
    sensor): each cell's nearest beam, the exact cone, reach and axis tests, eq. 2-5 and the
    log-odds sum of eq. 8. ``odds``, ``touched``, ``mantissa`` and ``beam`` are scratch of at
    least ``at`` elements, and ``cells`` is overwritten (the touched ones packed first)."""
    n = angles.shape[0]
    first_angle = angles[0]
    step = (angles[n - 1] - first_angle) / (n - 1) if n > 1 else 1.0
    per_step = 1.0 / step
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    half_over_r, half_over_beta = 0.5 / big_r, 0.5 / beta
    axis_error = _axis_error(yaw, uniform)
    # The polar coordinates go to odds and touched until the last loop overwrites them; this
    # loop vectorises, while the beam look-ups (gathers) get a loop of their own.
    for i in range(at):
        r, theta = _polar(dxs[i], dys[i], cos_yaw, sin_yaw)
        odds[i], touched[i] = r, theta
        beam[i] = int(min(max((theta - first_angle) * per_step, 0.0), n - 1.0) + 0.5)
    if not uniform:
        for i in range(at):
            beam[i] = _nearest_beam(touched[i], beam[i], angles)
    # The touched cells are packed to the front (r, |alpha|, their beam's echo in mantissa until
    # the logarithm needs it, cell), so that the model and the logarithm run only on them: a
    # window holds many cells no beam reaches. Every cell is written and the count advanced by
    # the test, without a branch, and the model's loop reads its echo without a gather, which
    # lets it vectorise. (The sonar's cone window is nearly all cone: there, packing cost a
    # third of the speed, so ``cone_update`` scores every cell of its window branch-free.)
    kept = 0
    for i in range(at):
        r, theta, k = odds[i], touched[i], beam[i]
        abs_alpha = abs(theta - angles[k])
        off_axis = abs(dys[i] * axis_x[k] - dxs[i] * axis_y[k])  # = r sin |alpha|
        if abs(off_axis - axis_halfwidth) <= axis_error * (r + 1.0):  # rare: the exact axis
            off_axis = abs(dys[i] * math.cos(yaw + angles[k]) - dxs[i] * math.sin(yaw + angles[k]))
        odds[kept], touched[kept], mantissa[kept], cells[kept] = r, abs_alpha, echo[k], cells[i]
        kept += (abs_alpha <= beta) & (r <= reach[k]) & (off_axis <= axis_halfwidth)
    for i in range(kept):
        s = mantissa[i]
        odds[i] = _odds(odds[i], 0.0 if on_axis else touched[i], s, big_r, half_over_r,
                        beta, half_over_beta, tol, max_occ, eps, s == math.inf)
    log_in_place(odds[:kept], mantissa[:kept])
    flat_logodds, flat_updates = logodds.reshape(-1), updates.reshape(-1)
    for i in range(kept):
        cell = cells[i]
        flat_logodds[cell] = min(max(flat_logodds[cell] + odds[i], clamp_lo), clamp_hi)
        flat_updates[cell] += 1
    return kept


@_SignalsDeferredOnLoad
@njit(cache=True, error_model="numpy")
def scan_update(logodds: np.ndarray, updates: np.ndarray, origin_x: float, origin_y: float,
                res: float, x: float, y: float, yaw: float, angles: np.ndarray,
                ranges: np.ndarray, beta: float, big_r: float, tol: float, max_occ: float,
                eps: float, clamp_lo: float, clamp_hi: float, on_axis: bool,
                no_return_reach: float, neighbours: bool, axis_halfwidth: float) -> int:
    """Add one laser scan (beam angles in the sensor frame, within [-pi, pi]) to the log-odds
    grid (eq. 8): each cell gets the update of its nearest beam; NaN beams update nothing. A beam
    with no return (+inf or >= R) clears up to ``no_return_reach`` (0: touches nothing) with free
    evidence only, and with ``neighbours`` only when both neighbouring beams had no return
    either. ``on_axis``: score each cell with the angular term of a cell on its beam's optic axis
    (alpha = 0) rather than its own alpha. ``axis_halfwidth`` (m, inf = the whole wedge): a beam
    touches only the cells whose centre lies within that distance of its axis. Returns the number
    of cells touched, or (changing nothing) -1 when the angles are not strictly ascending, -2
    when they leave [-pi, pi].

    The nearest beam is argmin_k |alpha - angle_k|, ties to the lower index; when the angles are
    evenly spaced (to 1e-12 rad) it is found by rounding (alpha - angle_0) / spacing."""
    status, reach, echo, axis_x, axis_y = _scan_beams(angles, ranges, yaw, big_r, tol,
                                                      no_return_reach, neighbours)
    if status <= 0:
        return status
    return _window_update(logodds, updates, origin_x, origin_y, res, x, y, yaw, angles,
                          status == 2, reach, echo, axis_x, axis_y,
                          _endpoint_box(x, y, axis_x, axis_y, reach), beta, big_r, tol, max_occ,
                          eps, clamp_lo, clamp_hi, on_axis, axis_halfwidth)


@njit(cache=True, error_model="numpy")
def _window_update(logodds: np.ndarray, updates: np.ndarray, origin_x: float, origin_y: float,
                   res: float, x: float, y: float, yaw: float, angles: np.ndarray,
                   uniform: bool, reach: np.ndarray, echo: np.ndarray, axis_x: np.ndarray,
                   axis_y: np.ndarray, box: tuple[float, float, float, float, float],
                   beta: float, big_r: float, tol: float, max_occ: float, eps: float,
                   clamp_lo: float, clamp_hi: float, on_axis: bool, axis_halfwidth: float) -> int:
    """``scan_update`` past its checks: every cell of the window around the beams' end points
    (``box``, from ``_endpoint_box``) tested and updated."""
    x_lo, x_hi, y_lo, y_hi, max_reach = box
    if max_reach == 0.0:
        return 0
    # the box widened by how far a cell centre can stray sideways from its beam (r * beta)
    slack = max_reach * beta
    c0, c1 = _cell_span(x_lo - slack, x_hi + slack, origin_x, res, logodds.shape[1])
    r0, r1 = _cell_span(y_lo - slack, y_hi + slack, origin_y, res, logodds.shape[0])
    if c0 > c1 or r0 > r1:
        return 0
    # evenly spaced beams: the cells inside their reach polygon, else (or when it cannot be
    # made) the window's disc and field of view
    segments, count = np.empty((0, 3), np.int64), -1
    if uniform:
        segments, count = _reach_segments(c0, c1, r0, r1, origin_x, origin_y, res, x, y,
                                          angles, beta, reach, axis_x, axis_y)
    if count < 0:
        segments, count = _scan_segments(c0, c1, r0, r1, origin_x, origin_y, res, x, y,
                                         yaw + angles[0] - beta, yaw + angles[-1] + beta,
                                         max_reach)
    cells, floats = _pack(segments, count, logodds.shape[1], origin_x, origin_y, res, x, y)
    at = cells.size
    return _score_cells(logodds, updates, cells, floats[0], floats[1], floats[2], floats[3],
                        floats[4], np.empty(at, np.int64), at, yaw, angles, uniform, reach,
                        echo, axis_x, axis_y, beta, big_r, tol, max_occ, eps, clamp_lo,
                        clamp_hi, on_axis, axis_halfwidth)


@njit(cache=True, error_model="numpy", inline="always")
def _axis_spare(halfwidth: float, res: float) -> int:
    """Columns (or rows) past a beam's end points that its strip must cover: a cell within
    ``halfwidth`` of the axis projects up to ``halfwidth`` beyond them along the stepped axis,
    plus one for the cells' rounding (2 for the default half-width of half a cell)."""
    return 1 + math.ceil(halfwidth / res)


@njit(cache=True, error_model="numpy")
def _axis_pack(mark: np.ndarray, stamp: int, cells: np.ndarray, dxs: np.ndarray,
               dys: np.ndarray, origin_x: float, origin_y: float, res: float, x: float,
               y: float, c: float, s: float, length: float, halfwidth: float, at: int) -> int:
    """Append to ``cells``/``dxs``/``dys`` from ``at`` every cell whose centre lies within
    ``halfwidth`` of the segment of ``length`` from (x, y) along the unit vector (c, s) (a
    superset: the columns, or rows, it spans with ``_axis_spare`` cells to spare, the cells of
    each within ``halfwidth`` of the line), skipping cells already marked with ``stamp``;
    returns the new count."""
    height, width = mark.shape
    flat = mark.reshape(-1)
    x_major = abs(c) >= abs(s)
    # along: the axis stepped cell by cell; across: the other one
    a0, a1 = (x, x + length * c) if x_major else (y, y + length * s)
    along_origin, across_origin = (origin_x, origin_y) if x_major else (origin_y, origin_x)
    along_n, across_n = (width, height) if x_major else (height, width)
    slope = s / c if x_major else c / s
    start = y if x_major else x
    base = x if x_major else y
    spare = _axis_spare(halfwidth, res)
    first = max(math.floor((min(a0, a1) - along_origin) / res) - spare, 0)
    last = min(math.floor((max(a0, a1) - along_origin) / res) + spare, along_n - 1)
    # In cells: the line's across coordinate (less the centres' 0.5) at column ``first``, its
    # step per column and the half-width, widened by 1e-6 cell so that rounding never drops a
    # cell the scoring's exact test would keep (the strip is a superset).
    across_at_first = (start + (along_origin + (first + 0.5) * res - base) * slope
                       - across_origin) / res - 0.5
    half = halfwidth / (abs(c) if x_major else abs(s)) / res + 1e-6
    for i in range(first, last + 1):
        centre = along_origin + (i + 0.5) * res
        line = across_at_first + (i - first) * slope
        lo = max(math.ceil(line - half), 0)
        hi = min(math.floor(line + half), across_n - 1)
        for j in range(lo, hi + 1):
            cell = j * width + i if x_major else i * width + j
            if flat[cell] == stamp:
                continue
            flat[cell] = stamp
            other = across_origin + (j + 0.5) * res
            cells[at] = cell
            dxs[at] = (centre if x_major else other) - x
            dys[at] = (other if x_major else centre) - y
            at += 1
    return at


@_SignalsDeferredOnLoad
@njit(cache=True, error_model="numpy")
def axis_scan_update(logodds: np.ndarray, updates: np.ndarray, mark: np.ndarray, stamp: int,
                     fbuf: np.ndarray, ibuf: np.ndarray, need: np.ndarray, origin_x: float,
                     origin_y: float, res: float, x: float, y: float, yaw: float,
                     angles: np.ndarray, ranges: np.ndarray, beta: float, big_r: float,
                     tol: float, max_occ: float, eps: float, clamp_lo: float, clamp_hi: float,
                     on_axis: bool, no_return_reach: float, neighbours: bool,
                     axis_halfwidth: float, axis_cost: float) -> int:
    """``scan_update`` for a finite ``axis_halfwidth``: the same cells and likelihoods, found
    by walking each beam's axis instead of testing every cell of the scan's window, in the
    caller's buffers (``mark``: int64 like the grid, ``fbuf`` float64 [5, N], ``ibuf`` int64
    [2, N]): nothing is allocated per scan but the per-beam arrays. Returns what
    ``scan_update`` returns, or (changing nothing) -3 with ``need[0]`` = the N required. When
    the scan's window holds fewer than ``axis_cost`` cells per cell the axes would visit, the
    window is the cheaper walk and is taken instead (``_window_update``, the same result)."""
    status, reach, echo, axis_x, axis_y = _scan_beams(angles, ranges, yaw, big_r, tol,
                                                      no_return_reach, neighbours)
    if status <= 0:
        return status
    n, uniform = angles.shape[0], status == 2
    bound = 0
    for k in range(n):
        if not reach[k] > 0.0:
            continue
        # columns spanned (+ 2 spares and 2 to round) times the cells of each within the
        # half-width
        bound += ((int(reach[k] / res) + 2 + 2 * _axis_spare(axis_halfwidth, res))
                  * (int(2.0 * axis_halfwidth * 1.4143 / res) + 2))
    # A dense short-range scan (a 683-beam Hokuyo) is cheaper over its window, a sparse
    # long-range one (180 beams down a corridor) on its axes: ``axis_cost`` window cells per
    # cell of the bound decide. Both walks give the same cells and values.
    box = _endpoint_box(x, y, axis_x, axis_y, reach)
    x_lo, x_hi, y_lo, y_hi, max_reach = box
    slack = 2.0 * (max_reach * beta + res)
    window = ((x_hi - x_lo + slack) / res) * ((y_hi - y_lo + slack) / res)
    if window < axis_cost * bound:
        return _window_update(logodds, updates, origin_x, origin_y, res, x, y, yaw, angles,
                              uniform, reach, echo, axis_x, axis_y, box, beta, big_r, tol,
                              max_occ, eps, clamp_lo, clamp_hi, on_axis, axis_halfwidth)
    if bound > fbuf.shape[1]:
        need[0] = bound
        return -3
    cells, beam = ibuf[0], ibuf[1]
    dxs, dys, odds, touched, mantissa = fbuf[0], fbuf[1], fbuf[2], fbuf[3], fbuf[4]
    at = 0
    for k in range(n):
        if reach[k] > 0.0:
            at = _axis_pack(mark, stamp, cells, dxs, dys, origin_x, origin_y, res, x, y,
                            axis_x[k], axis_y[k], reach[k], axis_halfwidth, at)
    return _score_cells(logodds, updates, cells, dxs, dys, odds, touched, mantissa, beam, at,
                        yaw, angles, uniform, reach, echo, axis_x, axis_y, beta, big_r, tol,
                        max_occ, eps, clamp_lo, clamp_hi, on_axis, axis_halfwidth)


@njit(cache=True, error_model="numpy")
def _beam_axes(angles: np.ndarray, yaw: float, uniform: bool) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors of the beams' axes in the map frame, (cos, sin)(yaw + angle): for evenly
    spaced beams only every ``_AXIS_ANCHOR_EVERY``-th exactly, the ones between rotated from it by
    the spacing, within ``_axis_error`` of the exact ones (libm's cos and sin were a tenth of a
    683-beam scan's time). Only the off-axis test of ``_score_cells`` depends on the last bits,
    and it takes the exact axis for the cells that lie that close to its edge."""
    n = angles.shape[0]
    axis_x, axis_y = np.empty(n), np.empty(n)
    step = (angles[n - 1] - angles[0]) / (n - 1) if n > 1 else 0.0
    cos_step, sin_step = math.cos(step), math.sin(step)
    for k in range(n):
        if not uniform or k % _AXIS_ANCHOR_EVERY == 0:
            axis_x[k], axis_y[k] = math.cos(yaw + angles[k]), math.sin(yaw + angles[k])
        else:
            c, s = axis_x[k - 1], axis_y[k - 1]
            axis_x[k], axis_y[k] = c * cos_step - s * sin_step, s * cos_step + c * sin_step
    return axis_x, axis_y


@njit(cache=True, error_model="numpy", inline="always")
def _axis_error(yaw: float, uniform: bool) -> float:
    """Four times a bound on |axis - exact axis| of ``_beam_axes`` (0 when every axis is exact):
    the even spacing's 1e-12 rad at both ends of a run, the rounding of yaw + angle, and 64
    rotations of a few units in the last place each."""
    return 4.0 * (2.1e-12 + 2.3e-16 * (abs(yaw) + math.pi)) if uniform else 0.0
