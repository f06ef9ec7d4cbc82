"""Tune one sensor's dedicated filter (eq. 10 or 11) against the blueprints.

The paper picked its band thresholds and outputs "after quantitative and qualitative analysis"
(section 7). Here they are searched: coordinate descent over every finite band edge and every
band output of the chosen sensor's filter, starting from a base preset (the paper's), maximising
a metric of the fused map against the blueprints, averaged over the recordings. Each recording's
unfiltered LGMs are built once (``TuningCase``); a candidate then costs one filter, one fusion and
one score over the blueprint's known cells.

Cross-validation reports what tuning is worth on recordings it did not see: the recordings are
split into K folds (leave-one-out by default); each fold is scored with the preset tuned on the
other folds and with the base preset.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import tomli_w

from analysis.align import blueprint_on
from analysis.filters import Band, FilterPreset, apply_filter
from analysis.fusion import fuse
from analysis.match import match_bits
from analysis.metrics import brier_score, evaluation_region, roc_auc
from analysis.options import (
    DEFAULT_FUSION,
    SEARCH_EDGE_STEP,
    SEARCH_OUTPUT_STEP,
    SENSORS,
    TUNING_METRIC_NAMES,
)
from dflog.errors import DflogError

if TYPE_CHECKING:
    from analysis.outputs import ProbabilityGrid



def _neg_brier(prob: np.ndarray, truth: np.ndarray) -> float:
    return -brier_score(prob, truth)


# Score functions to maximise, of (fused prob, truth) over the evaluation cells.
# (names in analysis.options, so --help lists them without loading numpy)
TUNING_METRICS: dict[str, Callable[[np.ndarray, np.ndarray], float]] = dict(
    zip(TUNING_METRIC_NAMES, (match_bits, _neg_brier, roc_auc), strict=True))


@dataclass(frozen=True)
class SearchGrid:
    """Candidate values: band edges and outputs on regular steps in [0, 1]; descent rounds."""

    edge_step: float = SEARCH_EDGE_STEP
    output_step: float = SEARCH_OUTPUT_STEP
    max_rounds: int = 4

    def edges(self) -> np.ndarray:
        return np.round(np.arange(0.0, 1.0 + 1e-9, self.edge_step), 6)

    def outputs(self) -> np.ndarray:
        return np.round(np.arange(0.0, 1.0 + 1e-9, self.output_step), 6)


@dataclass(frozen=True)
class TuningCase:
    """One recording, reduced to what scoring a filter needs: both unfiltered LGMs and the
    blueprint, over the blueprint's known cells only (1-D arrays, same order)."""

    name: str
    sonar_prob: np.ndarray
    sonar_known: np.ndarray
    laser_prob: np.ndarray
    laser_known: np.ndarray
    truth: np.ndarray  # 0 free / 100 occupied

    @classmethod
    def from_grids(cls, name: str, sonar: ProbabilityGrid | None,
                   laser: ProbabilityGrid | None, truth: np.ndarray) -> TuningCase:
        """From the ``sonar`` and ``laser`` LGMs (None: the recording has no such sensor, as
        if it had observed nothing) and the blueprint raster on their frame."""
        region = evaluation_region(truth)
        if not region.any():
            raise DflogError(f"{name}: the blueprint knows no cell of the grid: nothing to tune "
                             "against")
        layers = [(np.full(int(region.sum()), 0.5), np.zeros(int(region.sum()), bool))
                  if grid is None else (grid.prob[region], grid.known[region])
                  for grid in (sonar, laser)]
        return cls(name, *layers[0], *layers[1], truth[region])


@dataclass(frozen=True)
class Scorer:
    """Scores a preset on cases: filter both LGMs, fuse by ``fusion``, apply ``metric``."""

    metric: str = "match"
    fusion: str = DEFAULT_FUSION

    def __post_init__(self) -> None:
        if self.metric not in TUNING_METRICS:
            raise DflogError(f"tuning metric {self.metric!r}: expected one of "
                             f"{', '.join(TUNING_METRICS)}")

    def case_score(self, case: TuningCase, preset: FilterPreset) -> float:
        sonar = apply_filter(case.sonar_prob, preset.sonar, case.sonar_known)
        laser = apply_filter(case.laser_prob, preset.laser, case.laser_known)
        fused, _ = fuse(sonar, case.sonar_known, laser, case.laser_known, self.fusion)
        return TUNING_METRICS[self.metric](fused, case.truth)

    def score(self, cases: Sequence[TuningCase], preset: FilterPreset) -> float:
        """Mean score over ``cases`` (each recording weighs the same)."""
        return float(np.mean([self.case_score(case, preset) for case in cases]))


@dataclass(frozen=True)
class FoldResult:
    """Scores on the held-out recordings of one fold."""

    held_out: tuple[str, ...]
    tuned: float
    base: float


@dataclass(frozen=True)
class TuningReport:
    """The preset tuned on all recordings, its score there, and the cross-validated scores."""

    preset: FilterPreset
    base: FilterPreset
    sensor: str
    metric: str
    score: float
    base_score: float
    folds: tuple[FoldResult, ...]

    def summary(self) -> str:
        """A plain-text report: the bands, then tuned against base on every held-out fold."""
        lines = [f"{self.sensor} filter tuned for {self.metric} on {self.folds_count_text()}:",
                 f"  training score {self.score:.4f} (base preset {self.base.name!r}: "
                 f"{self.base_score:.4f})"]
        lines += [f"  band {i}: {_band_text(band)}"
                  for i, band in enumerate(getattr(self.preset, self.sensor))]
        if self.folds:
            lines.append("  held-out (cross-validation):")
            for fold in self.folds:
                lines.append(f"    {', '.join(fold.held_out)}: tuned {fold.tuned:.4f}, "
                             f"base {fold.base:.4f}")
            tuned = np.mean([f.tuned for f in self.folds])
            base = np.mean([f.base for f in self.folds])
            lines.append(f"    mean: tuned {tuned:.4f}, base {base:.4f}")
        return "\n".join(lines)

    def folds_count_text(self) -> str:
        return f"{len(self.folds)} fold(s)" if self.folds else "all recordings (no folds)"


def _band_text(band: Band) -> str:
    low = "" if math.isinf(band.lower) else f"{band.lower:g} < "
    high = "" if math.isinf(band.upper) else f" < {band.upper:g}"
    return f"{low}P{high} -> {band.output:g}"


def _with_bands(preset: FilterPreset, sensor: str, bands: tuple[Band, ...]) -> FilterPreset:
    return replace(preset, **{sensor: bands})


def tune_filter(cases: Sequence[TuningCase], base: FilterPreset, sensor: str,
                scorer: Scorer, grid: SearchGrid | None = None) -> tuple[FilterPreset, float]:
    """Coordinate descent from ``base`` over ``sensor``'s band edges and outputs.

    Each round tries every candidate value for each parameter in turn (edges keep
    lower < upper; an infinite edge stays infinite) and keeps the best, staying put on a tie.
    Stops after a round without improvement or ``grid.max_rounds`` rounds.
    """
    if sensor not in SENSORS:
        raise DflogError(f"sensor {sensor!r}: expected one of {', '.join(SENSORS)}")
    if not cases:
        raise DflogError("tuning needs at least one recording")
    grid = grid or SearchGrid()
    bands = list(getattr(base, sensor))
    if not bands:
        raise DflogError(f"preset {base.name!r} has no {sensor} bands to tune")
    best = scorer.score(cases, base)
    for _ in range(grid.max_rounds):
        improved = False
        for index in range(len(bands)):
            for field_name in ("lower", "upper", "output"):
                current = getattr(bands[index], field_name)
                if math.isinf(current):
                    continue
                choices = grid.outputs() if field_name == "output" else grid.edges()
                for value in choices:
                    band = replace(bands[index], **{field_name: float(value)})
                    if not band.lower < band.upper or value == current:
                        continue
                    trial = [*bands[:index], band, *bands[index + 1:]]
                    score = scorer.score(cases, _with_bands(base, sensor, tuple(trial)))
                    if score > best + 1e-12:
                        best, bands, improved = score, trial, True
        if not improved:
            break
    return _with_bands(base, sensor, tuple(bands)), best


def check_folds(count: int, folds: int | None) -> None:
    """Refuse ``folds`` (None = leave-one-out, or no cross-validation for one recording) for
    ``count`` recordings before anything is built."""
    if folds is None:
        return
    if count < 2:
        raise DflogError(f"--folds {folds}: cross-validation needs at least 2 recordings")
    if not 2 <= folds <= count:
        raise DflogError(f"--folds {folds}: expected 2..{count} for {count} recording(s) "
                         "(cross-validation needs a recording to hold out and one to tune on)")


def folds_of(count: int, folds: int | None) -> list[list[int]]:
    """Case indices dealt round-robin into ``folds`` folds (None = leave-one-out)."""
    check_folds(count, count if folds is None else folds)
    folds = count if folds is None else folds
    return [list(range(k, count, folds)) for k in range(folds)]


def tune_with_validation(cases: Sequence[TuningCase], base: FilterPreset, sensor: str,
                         scorer: Scorer, folds: int | None = None,
                         grid: SearchGrid | None = None, name: str = "tuned") -> TuningReport:
    """Tune on all cases; cross-validate over ``folds`` folds when there are 2+ recordings."""
    check_folds(len(cases), folds)
    results = []
    if len(cases) >= 2:
        for held in folds_of(len(cases), folds):
            training = [case for i, case in enumerate(cases) if i not in held]
            testing = [cases[i] for i in held]
            tuned, _ = tune_filter(training, base, sensor, scorer, grid)
            results.append(FoldResult(tuple(case.name for case in testing),
                                      scorer.score(testing, tuned), scorer.score(testing, base)))
    preset, score = tune_filter(cases, base, sensor, scorer, grid)
    description = (f"{sensor} filter tuned for {scorer.metric} (fusion {scorer.fusion}) on "
                   f"{len(cases)} recording(s), from preset {base.name!r}")
    preset = replace(preset, name=name, description=description)
    return TuningReport(preset, base, sensor, scorer.metric, score, scorer.score(cases, base),
                        tuple(results))


def load_case(path: str, build_options: dict[str, object], sensor: str) -> TuningCase:
    """Build one recording once and keep its unfiltered LGMs and blueprint for tuning
    ``sensor``'s filter; a recording without that sensor is refused before it is built."""
    from analysis import BuildConfig, iter_build
    from dflog.recording.reader import open_recording

    recording = open_recording(path)
    if recording.blueprint is None:
        raise DflogError(f"{path}: no blueprint attached (blueprint.toml): nothing to tune "
                         "against")
    build = iter_build(recording, BuildConfig(**{**build_options, "snapshot": "end"}))
    if sensor in build.report.skipped:
        raise DflogError(f"{path}: {build.report.skipped[sensor]}: nothing to tune the {sensor} "
                         "filter on")
    truth = blueprint_on(recording.blueprint, build.frame)
    *_, final = build  # with snapshot "end", the one snapshot of the final state
    return TuningCase.from_grids(path, final.grids.get("sonar"), final.grids.get("laser"), truth)


def preset_toml(preset: FilterPreset) -> str:
    """``preset`` in the layout of analysis/presets/*.toml: one [[sonar]] / [[laser]] table per
    band, in order, infinite edges left out."""
    lines = ["# Dedicated-filter preset made by `dflog tune`: open intervals, first matching band",
             "# wins, unmatched values unchanged (see analysis/filters.py).",
             tomli_w.dumps({"name": preset.name, "description": preset.description}).rstrip()]
    for sensor in SENSORS:
        for band in getattr(preset, sensor):
            lines += ["", f"[[{sensor}]]  # {_band_text(band)}"]
            lines += [f"{key} = {value!r}" for key, value in
                      (("lower", band.lower), ("upper", band.upper), ("output", band.output))
                      if not math.isinf(value)]
    return "\n".join(lines) + "\n"
