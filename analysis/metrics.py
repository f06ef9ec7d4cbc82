"""Blueprint metrics: how well a probability grid matches the reference map.

Pure functions of arrays on one grid frame (see ``analysis.align`` to put a blueprint on it):

- ``prob``: float64[H, W] occupancy probability, 0.5 = never observed;
- ``known``: bool[H, W], the cells the map has evidence for;
- ``truth``: int8[H, W] blueprint raster, -1 unknown / 0 free / 100 occupied.

Every metric is evaluated over the *evaluation region*: the cells the blueprint knows (truth 0 or
100). A map cell is *occupied* when its probability is above 0.5 and *free* when below. A metric
that has nothing to measure (no occupied truth, no occupied map cell...) is NaN. The formulas are
in docs/metrics.md.

The boundary scores also need the *observable faces* (``analysis.observable``): the occupied
cells the rig's sensors could have reached. Without them (``faces=None``) they are NaN.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from analysis.match import MATCH_CLAMP, match_bits
from dflog.errors import DflogError
from dflog.world.blueprint import FREE, OCCUPIED, GridFrame

OCCUPIED_THRESHOLD = 0.5


@dataclass(frozen=True)
class MetricOptions:
    """Parameters of the geometric metrics, in cells of the evaluated grid."""

    near_wall_cells: float = 3.0          # occupied-thickness neighbourhood of a true wall
    double_boundary_min_cells: float = 2.0  # nearest a second boundary can be
    double_boundary_max_cells: float = 6.0  # farthest offset still counted as a double boundary
    # One clamp every map's probabilities go through before the ``*_clamped`` scores, so that
    # no map-maker's own clamp (a fusion's trust bounds) wins the log score by itself.
    clamp: tuple[float, float] = (0.02, 0.98)


BOUNDARY_TOLERANCES: tuple[int, ...] = (0, 1, 2, 3)  # cells
BOUNDARY_NAMES: tuple[str, ...] = tuple(
    f"boundary_{kind}_k{k}" for k in BOUNDARY_TOLERANCES for kind in ("precision", "recall", "f"))


def evaluation_region(truth: np.ndarray) -> np.ndarray:
    """The cells the blueprint knows (free or occupied): where every metric is evaluated."""
    return (truth == FREE) | (truth == OCCUPIED)


def _ratio(numerator: float, denominator: float) -> float:
    return float(numerator / denominator) if denominator else float("nan")


def brier_score(prob: np.ndarray, truth: np.ndarray) -> float:
    """Mean squared error of the probability against the blueprint state (0 free, 1 occupied)."""
    region = evaluation_region(truth)
    if not region.any():
        return float("nan")
    target = (truth[region] == OCCUPIED).astype(np.float64)
    return float(np.mean((prob[region] - target) ** 2))


def cross_entropy_bits(prob: np.ndarray, truth: np.ndarray) -> float:
    """Mean -log2 P(true state), P clamped as MATCH clamps it (finite on a certainly wrong cell).

    Equals 1 - MATCH; kept because it is the form the literature reports.
    """
    region = evaluation_region(truth)
    if not region.any():
        return float("nan")
    p = np.clip(prob[region], *MATCH_CLAMP)
    p_true = np.where(truth[region] == OCCUPIED, p, 1.0 - p)
    return float(np.mean(-np.log2(p_true)))


def roc_auc(prob: np.ndarray, truth: np.ndarray) -> float:
    """Area under the ROC curve of ``prob`` separating occupied from free blueprint cells.

    Mann-Whitney form: the share of (occupied, free) pairs where the occupied cell scores
    higher, a tie counting 1/2.
    """
    region = evaluation_region(truth)
    scores = prob[region]
    positive = truth[region] == OCCUPIED
    occupied, free = scores[positive], np.sort(scores[~positive])
    if occupied.size == 0 or free.size == 0:
        return float("nan")
    below = np.searchsorted(free, occupied, side="left")
    tied = np.searchsorted(free, occupied, side="right") - below
    return float((below.sum() + 0.5 * tied.sum()) / (occupied.size * free.size))


def occupancy_confusion(prob: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Precision, recall, F1 and IoU of map-occupied (P > 0.5) against blueprint-occupied cells."""
    region = evaluation_region(truth)
    predicted = (prob > OCCUPIED_THRESHOLD) & region
    actual = truth == OCCUPIED
    tp = float(np.sum(predicted & actual))
    fp = float(np.sum(predicted & ~actual))
    fn = float(np.sum(~predicted & actual))
    return {
        "precision": _ratio(tp, tp + fp),
        "recall": _ratio(tp, tp + fn),
        "f1": _ratio(2 * tp, 2 * tp + fp + fn),
        "iou": _ratio(tp, tp + fp + fn),
    }


def boundary_scores(prob: np.ndarray, truth: np.ndarray, faces: np.ndarray,
                    tolerances: tuple[int, ...] = BOUNDARY_TOLERANCES) -> dict[str, float]:
    """Precision, recall and F of the map's occupied cells against the observable faces ``F``,
    each cell matched within ``k`` cells, for every ``k`` of ``tolerances``.

    ``M`` are the map-occupied cells of the evaluation region, ``T`` the blueprint-occupied ones.
    precision_k = #{c in M : d_F(c) <= k or c in T} / #M: an occupied mark is right on a truly
    occupied cell (the inside of a wall no sensor sees is not an error) or within k cells of a
    face; recall_k = #{f in F : d_M(f) <= k} / #F: a face no sensor could reach is not asked
    for. F_k is their harmonic mean. Distances are between cell centres (Euclidean).
    """
    region = evaluation_region(truth)
    mapped = (prob > OCCUPIED_THRESHOLD) & region
    actual = truth == OCCUPIED
    faces = faces & actual
    out: dict[str, float] = {}
    if not faces.any():
        return {f"boundary_{kind}_k{k}": float("nan") for k in tolerances
                for kind in ("precision", "recall", "f")}
    to_face = _distance_to(faces)
    to_map = _distance_to(mapped) if mapped.any() else np.full(truth.shape, np.inf)
    for k in tolerances:
        precision = _ratio(float(np.sum(mapped & ((to_face <= k) | actual))), float(mapped.sum()))
        recall = _ratio(float(np.sum(faces & (to_map <= k))), float(faces.sum()))
        out[f"boundary_precision_k{k}"] = precision
        out[f"boundary_recall_k{k}"] = recall
        # A map that marks nothing finds no face: F is 0 then, though its precision is NaN.
        out[f"boundary_f_k{k}"] = (2 * precision * recall / (precision + recall)
                                   if recall > 0 else 0.0)
    return out


def clamped_scores(prob: np.ndarray, truth: np.ndarray,
                   clamp: tuple[float, float]) -> dict[str, float]:
    """MATCH and Brier of the map with its probabilities clamped to ``clamp`` first: every map
    judged through the same bounds."""
    clamped = np.clip(prob, *clamp)
    return {"match_bits_clamped": match_bits(clamped, truth),
            "brier_clamped": brier_score(clamped, truth)}


def _distance_to(cells: np.ndarray) -> np.ndarray:
    """Euclidean distance, in cells, from every cell to the nearest cell of ``cells``."""
    from scipy import ndimage  # scipy loads when a metric is computed

    return ndimage.distance_transform_edt(~cells)


def chamfer_distances(prob: np.ndarray, truth: np.ndarray,
                      resolution: float) -> dict[str, float]:
    """Distances (metres) between map-occupied and blueprint-occupied cells, both ways.

    map->blueprint: for each map-occupied cell of the evaluation region, the distance to the
    nearest blueprint-occupied cell; blueprint->map the reverse. Mean and 95th percentile of each,
    the symmetric chamfer distance (the mean of the two means) and the 95th-percentile Hausdorff
    distance: the larger of the two percentiles.
    """
    region = evaluation_region(truth)
    mapped = (prob > OCCUPIED_THRESHOLD) & region
    actual = truth == OCCUPIED
    nan = float("nan")
    out = dict.fromkeys(("chamfer_map_to_blueprint_mean_m", "chamfer_map_to_blueprint_p95_m",
                         "chamfer_blueprint_to_map_mean_m", "chamfer_blueprint_to_map_p95_m",
                         "chamfer_m", "hausdorff_p95_m"), nan)
    if not mapped.any() or not actual.any():
        return out
    to_truth = _distance_to(actual)[mapped] * resolution
    to_map = _distance_to(mapped)[actual] * resolution
    out["chamfer_map_to_blueprint_mean_m"] = float(to_truth.mean())
    out["chamfer_map_to_blueprint_p95_m"] = float(np.percentile(to_truth, 95))
    out["chamfer_blueprint_to_map_mean_m"] = float(to_map.mean())
    out["chamfer_blueprint_to_map_p95_m"] = float(np.percentile(to_map, 95))
    out["chamfer_m"] = (out["chamfer_map_to_blueprint_mean_m"]
                        + out["chamfer_blueprint_to_map_mean_m"]) / 2.0
    out["hausdorff_p95_m"] = max(out["chamfer_map_to_blueprint_p95_m"],
                                 out["chamfer_blueprint_to_map_p95_m"])
    return out


def occupied_thickness_ratio(prob: np.ndarray, truth: np.ndarray,
                             near_wall_cells: float = 3.0) -> float:
    """Map-occupied cells within ``near_wall_cells`` of a true wall, per blueprint-occupied cell.

    1 means walls as thick as the blueprint's; 2 means twice as thick (sonar's wide beam); below 1
    means walls with gaps.
    """
    actual = truth == OCCUPIED
    if not actual.any():
        return float("nan")
    mapped = (prob > OCCUPIED_THRESHOLD) & evaluation_region(truth)
    near = _distance_to(actual) <= near_wall_cells
    return float(np.sum(mapped & near) / np.sum(actual))


def double_boundary_share(prob: np.ndarray, truth: np.ndarray, min_cells: float = 2.0,
                          max_cells: float = 6.0) -> float:
    """Share of map-occupied cells that form a second boundary beside a true wall.

    A map-occupied cell c counts when its distance d to the nearest blueprint-occupied cell t is
    in [min_cells, max_cells] and at least one map-free cell (P < 0.5) lies on the straight segment
    between c and t: a parallel, offset copy of the wall rather than a thick wall. The share is
    taken over all map-occupied cells of the evaluation region.
    """
    actual = truth == OCCUPIED
    mapped = (prob > OCCUPIED_THRESHOLD) & evaluation_region(truth)
    if not actual.any() or not mapped.any():
        return float("nan")
    from scipy import ndimage

    distance, nearest = ndimage.distance_transform_edt(~actual, return_indices=True)
    candidate = mapped & (distance >= min_cells) & (distance <= max_cells)
    rows, cols = np.nonzero(candidate)
    if rows.size == 0:
        return 0.0
    wall_rows = nearest[0][rows, cols]
    wall_cols = nearest[1][rows, cols]
    # Points along each segment, dense enough (quarter-cell steps) to visit every cell it crosses.
    t = np.linspace(0.0, 1.0, int(np.ceil(4 * max_cells)) + 1)[None, :]
    seg_rows = np.floor(rows[:, None] + t * (wall_rows - rows)[:, None] + 0.5).astype(np.int64)
    seg_cols = np.floor(cols[:, None] + t * (wall_cols - cols)[:, None] + 0.5).astype(np.int64)
    between = ~(((seg_rows == rows[:, None]) & (seg_cols == cols[:, None]))
                | ((seg_rows == wall_rows[:, None]) & (seg_cols == wall_cols[:, None])))
    free = prob[seg_rows, seg_cols] < OCCUPIED_THRESHOLD
    separated = np.any(free & between, axis=1)
    return float(separated.sum() / mapped.sum())


def unknown_fraction(known: np.ndarray, truth: np.ndarray) -> float:
    """Fraction of the blueprint's known cells that the map has no evidence for."""
    region = evaluation_region(truth)
    if not region.any():
        return float("nan")
    return float(np.mean(~known[region]))


@dataclass(frozen=True)
class MetricInputs:
    """What a metric is computed from: one grid (``prob``, ``known``) against its blueprint
    raster ``truth`` on the same frame, the cell size (m), the options, and the observable faces
    (``analysis.observable``; None when not swept)."""

    prob: np.ndarray
    known: np.ndarray
    truth: np.ndarray
    resolution: float
    options: MetricOptions
    faces: np.ndarray | None = None


@dataclass(frozen=True)
class Metric:
    """Scores computed together: ``senses`` names each score, in report order, with its sense
    (+1 larger is better, -1 smaller is better, 0 neither); ``compute`` gives them all. A
    metric that ``needs_faces`` is NaN without the observable faces."""

    senses: dict[str, int]
    compute: Callable[[MetricInputs], Mapping[str, float]]
    needs_faces: bool = False


METRICS: list[Metric] = []


def register(metric: Metric) -> Metric:
    """Add a metric to every blueprint evaluation (a score name taken already is refused)."""
    taken = set(metric_names()) & set(metric.senses)
    if taken:
        raise ValueError(f"metric {sorted(taken)[0]!r} is registered already")
    METRICS.append(metric)
    return metric


def metric_names() -> tuple[str, ...]:
    """Every registered score, in report order."""
    return tuple(name for metric in METRICS for name in metric.senses)


def metric_sense() -> dict[str, int]:
    """Each registered score's sense (+1 larger is better, -1 smaller, 0 neither)."""
    return {name: sense for metric in METRICS for name, sense in metric.senses.items()}


def blueprint_metrics(prob: np.ndarray, known: np.ndarray, truth: np.ndarray, resolution: float,
                      options: MetricOptions | None = None,
                      faces: np.ndarray | None = None) -> dict[str, float]:
    """Every registered metric (``metric_names()``) for one grid against its aligned blueprint
    raster; the boundary scores against ``faces`` (bool[H, W], ``analysis.observable``), NaN
    without."""
    if prob.shape != truth.shape or known.shape != truth.shape:
        raise DflogError(f"metrics: grid {prob.shape}, known mask {known.shape} and blueprint "
                         f"{truth.shape}: expected one shape (put the blueprint on the grid's "
                         "frame first, analysis.align.blueprint_on)")
    inputs = MetricInputs(prob, known, truth, resolution, options or MetricOptions(), faces)
    values: dict[str, float] = {}
    for metric in METRICS:
        if metric.needs_faces and faces is None:
            values.update(dict.fromkeys(metric.senses, float("nan")))
        else:
            values.update(metric.compute(inputs))
    return {name: values[name] for name in metric_names()}


# The shipped metrics, in the order tables report them (docs/metrics.md has the formulas).
register(Metric({name: 1 for name in BOUNDARY_NAMES},
                lambda m: boundary_scores(m.prob, m.truth, m.faces), needs_faces=True))
register(Metric({"match_bits_clamped": 1, "brier_clamped": -1},
                lambda m: clamped_scores(m.prob, m.truth, m.options.clamp)))
register(Metric({"match_bits": 1}, lambda m: {"match_bits": match_bits(m.prob, m.truth)}))
register(Metric({"brier": -1}, lambda m: {"brier": brier_score(m.prob, m.truth)}))
register(Metric({"cross_entropy_bits": -1},
                lambda m: {"cross_entropy_bits": cross_entropy_bits(m.prob, m.truth)}))
register(Metric({"roc_auc": 1}, lambda m: {"roc_auc": roc_auc(m.prob, m.truth)}))
register(Metric({"precision": 1, "recall": 1, "f1": 1, "iou": 1},
                lambda m: occupancy_confusion(m.prob, m.truth)))
register(Metric({"chamfer_map_to_blueprint_mean_m": -1, "chamfer_map_to_blueprint_p95_m": -1,
                 "chamfer_blueprint_to_map_mean_m": -1, "chamfer_blueprint_to_map_p95_m": -1,
                 "chamfer_m": -1, "hausdorff_p95_m": -1},
                lambda m: chamfer_distances(m.prob, m.truth, m.resolution)))
register(Metric({"occupied_thickness_ratio": 0}, lambda m: {
    "occupied_thickness_ratio": occupied_thickness_ratio(m.prob, m.truth,
                                                         m.options.near_wall_cells)}))
register(Metric({"double_boundary_share": -1}, lambda m: {
    "double_boundary_share": double_boundary_share(m.prob, m.truth,
                                                   m.options.double_boundary_min_cells,
                                                   m.options.double_boundary_max_cells)}))
register(Metric({"unknown_fraction": -1},
                lambda m: {"unknown_fraction": unknown_fraction(m.known, m.truth)}))

# The shipped metrics' names and senses, for tables and checks that list them up front; a
# metric registered later is in ``metric_names()`` and ``metric_sense()``.
METRIC_NAMES: tuple[str, ...] = metric_names()
METRIC_SENSE: dict[str, int] = metric_sense()


def path_corridor_share(prob: np.ndarray, truth: np.ndarray, frame: GridFrame, xs: np.ndarray,
                        ys: np.ndarray, radius_m: float) -> float:
    """Share of the corridor cells that the map calls occupied (P > 0.5).

    The corridor: every cell the blueprint calls free whose centre lies within ``radius_m``
    (centre to centre) of a cell holding one of the path's samples (``xs``, ``ys``, map frame;
    samples off the grid are dropped). Only with ``radius_m`` at most the robot's own radius
    (``recorders.sim.session.robot_radius`` of its rig: the sonar ring's) is the corridor the
    floor the robot swept, free by construction since it drove there; a wider radius also counts
    the free cells in front of the walls it passed, where a sensor's range tolerance thickens a
    wall onto free floor. NaN when no corridor cell lies on the grid.
    """
    cols = np.floor((np.asarray(xs) - frame.origin_x) / frame.resolution).astype(np.int64)
    rows = np.floor((np.asarray(ys) - frame.origin_y) / frame.resolution).astype(np.int64)
    on = (cols >= 0) & (cols < frame.width) & (rows >= 0) & (rows < frame.height)
    path = np.zeros(truth.shape, bool)
    path[rows[on], cols[on]] = True
    # in cells, with a hair of slack: 0.15 m / 0.05 m is 2.9999999999999996 in floating point
    near = (_distance_to(path) <= radius_m / frame.resolution + 1e-9) & (truth == FREE)
    return _ratio(float(np.sum(prob[near] > OCCUPIED_THRESHOLD)), float(near.sum()))
