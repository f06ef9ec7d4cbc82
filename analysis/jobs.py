"""One recording's metrics job and its result: what ``analysis.batch`` runs locally and
``analysis.cluster`` sends to Dask workers (both import these; neither imports the other's
runner)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from analysis.metrics import MetricOptions
from analysis.rebuild.config import REPORT_GRIDS
from dflog.errors import RecordingError
from dflog.recording.reader import Recording, open_recording
from dflog.world.blueprint import Blueprint, SampleBlock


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


def open_scored(path: str) -> tuple[Recording, Blueprint, str]:
    """A recording to score against its blueprint: the recording, the blueprint and the
    environment's name (the session's, else the file's stem). RecordingError without one."""
    recording = open_recording(path)
    blueprint = recording.blueprint
    if blueprint is None:
        raise RecordingError(f"{path}: no blueprint attached (blueprint.toml): expected a "
                             "recording of a known environment to score against")
    return recording, blueprint, recording.session.get("environment", Path(path).stem)
