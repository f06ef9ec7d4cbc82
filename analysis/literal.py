"""The paper's equations one cell at a time, in plain Python: the reference the compiled LGMs are
proved equal to (tests) and measured against (``dflog bench``)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from dflog.world.se2 import wrap_angle

if TYPE_CHECKING:
    from analysis.sensor_model import ConeModel, LaserModel
    from dflog.world.blueprint import GridFrame


def literal_cone_update(prob: list[list[float]], frame: GridFrame, x: float, y: float,
                        yaw: float, s: float, model: ConeModel,
                        window: tuple[int, int, int, int] | None = None) -> None:
    """One sonar reading into a grid of probabilities, the paper's equations one cell at a time:
    Murphy's cone (eq. 2-5) and the recursive Bayes update (eq. 8), prior 0.5.

    ``window`` = (col_first, col_last, row_first, row_last) limits the cells visited (default:
    all). A cell is in the cone when |alpha| <= beta and r <= min(s + tolerance, R), alpha being
    the bearing of its centre from the sensor axis (0 for a centre at the sensor itself); a no
    echo reaches ``model.no_echo_reach`` instead, and its Region II (every Region II under
    ``region_two = "floor"``) has P(s|O) <= 0.5.
    """
    beta, big_r, tol = model.beta, model.max_range, model.tolerance
    if not s >= 0.0:
        return
    no_echo = s >= big_r
    reach = min(model.no_echo_reach, big_r) if no_echo else min(s + tol, big_r)
    floor = no_echo or model.region_two == "floor"  # Region II gives free evidence only
    c0, c1, r0, r1 = window or (0, frame.width - 1, 0, frame.height - 1)
    for row in range(r0, r1 + 1):
        cy = frame.origin_y + (row + 0.5) * frame.resolution
        for col in range(c0, c1 + 1):
            cx = frame.origin_x + (col + 0.5) * frame.resolution
            dx, dy = cx - x, cy - y
            r = math.sqrt(dx * dx + dy * dy)
            alpha = 0.0
            if r > 0.0:
                alpha = wrap_angle(math.atan2(dy, dx) - yaw)
            if abs(alpha) > beta or r > reach:
                continue
            belief = ((big_r - r) / big_r + (beta - abs(alpha)) / beta) / 2.0
            if not no_echo and abs(r - s) <= tol:
                p_occ = belief * model.max_occupied  # eq. 2 (Region I)
            else:
                p_occ = 1.0 - belief  # eq. 4 with eq. 5 (Region II)
                p_occ = min(p_occ, 0.5) if floor else p_occ
            p_occ = min(max(p_occ, model.epsilon), 1.0 - model.epsilon)
            prob[row][col] = bayes_update(prob[row][col], p_occ)


def bayes_update(old: float, p_occ: float) -> float:
    """Eq. 8: a cell's probability after a reading of likelihood P(s|O) = ``p_occ``."""
    return p_occ * old / (p_occ * old + (1.0 - p_occ) * (1.0 - old))


def literal_scan_update(prob: list[list[float]], frame: GridFrame, x: float, y: float,
                        yaw: float, angles: list[float], ranges: list[float],
                        model: LaserModel) -> None:
    """One laser scan into a grid of probabilities, one cell at a time: each cell takes the
    reading of its nearest kept beam (brute force over the beams, after ``model.group``),
    Murphy's cone around that beam (eq. 2-5, with the angular term of the optic axis when
    ``model.on_axis``), the no-return policy and axis half-width, and eq. 8."""
    beta, big_r, tol = model.beam_half_angle, model.max_range, model.tolerance
    angles, ranges = angles[::model.group], ranges[::model.group]
    for row in range(frame.height):
        for col in range(frame.width):
            dx = frame.origin_x + (col + 0.5) * frame.resolution - x
            dy = frame.origin_y + (row + 0.5) * frame.resolution - y
            r = math.sqrt(dx * dx + dy * dy)
            bearing = 0.0
            if r > 0:
                bearing = (math.atan2(dy, dx) - yaw + math.pi) % (2 * math.pi) - math.pi
            k = min(range(len(angles)), key=lambda i: abs(bearing - angles[i]))
            s, alpha = ranges[k], abs(bearing - angles[k])
            if not s >= 0 or alpha > beta:
                continue
            no_echo = s >= big_r
            if r > (min(model.no_return_reach, big_r) if no_echo else min(s + tol, big_r)):
                continue
            if r * math.sin(alpha) > model.axis_halfwidth:
                continue
            if no_echo and model.no_return_neighbours and any(
                    0 <= i < len(ranges) and not ranges[i] >= big_r for i in (k - 1, k + 1)):
                continue
            angular = 1.0 if model.on_axis else (beta - alpha) / beta
            belief = ((big_r - r) / big_r + angular) / 2
            p = belief * model.max_occupied if not no_echo and abs(r - s) <= tol else 1 - belief
            p = min(p, 0.5) if no_echo else p
            p = min(max(p, model.epsilon), 1 - model.epsilon)
            prob[row][col] = bayes_update(prob[row][col], p)
