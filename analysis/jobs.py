"""One recording's metrics job and its result: what ``analysis.batch`` runs locally and
``analysis.cluster`` sends to Dask workers (both import these; neither imports the other's
runner)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from analysis.build.config import REPORT_GRIDS
from analysis.metrics import MetricOptions
from dflog.world.blueprint import SampleBlock


@dataclass(frozen=True)
class MetricsJob:
    """Everything a worker needs to evaluate one recording (picklable, small)."""

    recording: str
    grids: tuple[str, ...] = REPORT_GRIDS
    per_step: bool = False
    std_formula: str = "sample"
    # Sample blocks given by the user (blueprint reference cells); None = the blueprint's own.
    sample_blocks: tuple[SampleBlock, ...] | None = None
    build_options: tuple[tuple[str, object], ...] = ()   # BuildConfig keyword arguments
    options: MetricOptions = field(default_factory=MetricOptions)


@dataclass
class RecordingResult:
    """The rows one recording contributes, and what went wrong with it."""

    recording: str
    environment: str = ""
    metrics: list[dict[str, object]] = field(default_factory=list)
    table1: list[dict[str, object]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)  # the recording's other rows still count
    failure: str | None = None                          # nothing of the recording counts


Evaluator = Callable[[MetricsJob], RecordingResult]
