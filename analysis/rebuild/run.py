"""The time-stepped build: every reading of a recording into the sonar and laser LGMs, in time
order, with snapshots of every derived grid along the way (the paper's Figure 3).

A snapshot turns the two LGMs into six grids: ``sonar`` and ``laser`` (the LGMs), ``conventional``
(the thresholding baseline, eq. 1), ``df_sonar`` and ``df_laser`` (the dedicated filters, eq. 10,
11) and ``fused`` (the fusion of the two filtered LGMs). Laser scans stream in batches, so memory
stays bounded by the grids whatever the recording's length.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from itertools import count
from typing import Any

import numpy as np

from analysis.conventional import common_threshold_lgm, conventional_map
from analysis.filters import FilterPreset, apply_filter
from analysis.fusion import fuse
from analysis.lgm import LogOddsGrid
from analysis.outputs import ProbabilityGrid
from analysis.rebuild.config import BASELINE_GRIDS, GRID_NAMES, BuildConfig, check_config
from analysis.rebuild.feeds import LaserFeed, SonarFeed, Update
from analysis.rebuild.plan import SCAN_BATCH, BuildPlan, plan_build
from analysis.sync import AFTER_TRACK, BEFORE_TRACK, IN_GAP, REASONS, UNKNOWN_FRAME
from dflog.recording.reader import Recording
from dflog.world.blueprint import GridFrame

SCAN_COUNT_KEYS = ("mapped", *(REASONS[code] for code in (BEFORE_TRACK, AFTER_TRACK, IN_GAP,
                                                          UNKNOWN_FRAME)))

ProgressCallback = Callable[[int, int], None]


@dataclass
class BuildReport:
    """What the build did with every reading, and what it could not build.

    ``counts`` maps "sonar" and "laser_beams" to a count per reason of ``analysis.sync.REASONS``
    (echo and no_echo are mapped, the others are not) and "laser_scans" to "mapped" and the
    track reasons. ``skipped`` maps a grid (or input) that was not built to why.
    """

    source: str
    frame: GridFrame
    counts: dict[str, dict[str, int]]
    skipped: dict[str, str]
    notes: list[str]
    poses: int
    invalid_poses: int
    pose_gaps: int
    nominal_pose_period_s: float
    max_pose_gap_s: float
    steps: int = 0
    snapshots: int = 0

    def to_dict(self) -> dict[str, Any]:
        """The report as plain JSON-able values."""
        return asdict(self)


@dataclass(frozen=True)
class Snapshot:
    """The grids after ``step`` mapped readings (sonar readings and laser scans), at recording
    time ``stamp_ns``; ``index`` counts snapshots from 0."""

    index: int
    step: int
    stamp_ns: int
    grids: dict[str, ProbabilityGrid]


class MapBuild:
    """A build in progress over a ``BuildPlan``: iterate it for its snapshots; ``report`` fills
    as it runs. No reading is applied until the first snapshot is asked for."""

    def __init__(self, plan: BuildPlan, progress: ProgressCallback | None = None) -> None:
        self.plan, self.progress = plan, progress
        track = plan.track
        self.report = BuildReport(
            source=plan.source, frame=plan.frame,
            counts={"sonar": dict.fromkeys(REASONS, 0),
                    "laser_scans": dict.fromkeys(SCAN_COUNT_KEYS, 0),
                    "laser_beams": dict.fromkeys(REASONS, 0)},
            skipped=dict(plan.skipped), notes=list(plan.notes), poses=int(track.stamp_ns.size),
            invalid_poses=track.invalid_poses, pose_gaps=track.gaps,
            nominal_pose_period_s=track.nominal_period_ns / 1e9,
            max_pose_gap_s=track.max_gap_ns / 1e9)
        clamp = plan.config.clamp
        self.sonar_lgm = (LogOddsGrid(plan.frame, clamp) if plan.sonar_table is not None
                          else None)
        self.laser_lgm = LogOddsGrid(plan.frame, clamp) if plan.laser_topic else None
        self._snapshots = self._run()

    @property
    def frame(self) -> GridFrame:
        """The grid every snapshot is on (the plan's)."""
        return self.plan.frame

    @property
    def config(self) -> BuildConfig:
        return self.plan.config

    @property
    def recording(self) -> Recording:
        return self.plan.recording

    def __iter__(self) -> MapBuild:
        return self

    def __next__(self) -> Snapshot:
        return next(self._snapshots)

    def grids(self, names: tuple[str, ...] = GRID_NAMES,
              config: BuildConfig | None = None) -> dict[str, ProbabilityGrid]:
        """The grids ``names`` (of ``GRID_NAMES`` and ``BASELINE_GRIDS``) the recording can give,
        from the LGMs as they stand now. ``config`` derives them with other post-processing keys
        (filter preset, fusion, baseline, trust) from the same LGMs; keys that shape the LGMs
        themselves are the plan's whatever ``config`` says."""
        config, preset = ((self.plan.config, self.plan.preset) if config is None
                          else (config, check_config(config)))
        frame = self.plan.frame
        shape = (frame.height, frame.width)
        nothing = (np.full(shape, 0.5), np.zeros(shape, bool))
        sonar = (self.sonar_lgm.probability(), self.sonar_lgm.known()) if self.sonar_lgm \
            else nothing
        laser = (self.laser_lgm.probability(), self.laser_lgm.known()) if self.laser_lgm \
            else nothing
        layers = derive_layers(sonar, laser, config, preset, names)
        return {name: ProbabilityGrid(*layers[name], frame)
                for name in names if name not in self.report.skipped}

    # -- the run -------------------------------------------------------------------------------

    def _run(self) -> Iterator[Snapshot]:
        """Apply the readings in time order, yielding the scheduled snapshots and a final one."""
        snapshot = self.plan.config.snapshot
        schedule = self._schedule()
        due = next(schedule, None)
        index, step, stamp, taken_at = 0, 0, self.plan.track.start_ns, -1
        for reading_stamp, apply in self.readings():
            while due is not None and due < reading_stamp:
                stamp = max(stamp, due)
                yield self._snapshot(index, step, stamp)
                index, taken_at, due = index + 1, step, next(schedule, None)
            apply()
            step += 1
            stamp = max(stamp, reading_stamp)
            if snapshot == "reading":
                yield self._snapshot(index, step, stamp)
                index, taken_at = index + 1, step
        if snapshot == "station":  # stations that end after the last reading
            for due_stamp in ([] if due is None else [due, *schedule]):
                stamp = max(stamp, due_stamp)
                yield self._snapshot(index, step, stamp)
                index, taken_at = index + 1, step
        if taken_at != step:
            yield self._snapshot(index, step, stamp)

    def _schedule(self) -> Iterator[int]:
        """Recording times (ns) of the snapshots taken between readings."""
        snapshot = self.plan.config.snapshot
        if snapshot == "station":
            return iter(self.plan.station_ends)
        if isinstance(snapshot, str):
            return iter(())
        period_ns = round(snapshot * 1e9)
        return (self.plan.track.start_ns + k * period_ns for k in count(1))

    def _snapshot(self, index: int, step: int, stamp_ns: int) -> Snapshot:
        self.report.steps, self.report.snapshots = step, index + 1
        return Snapshot(index, step, int(stamp_ns), self.grids())

    def readings(self) -> Iterator[tuple[int, Update]]:
        """(stamp, update) of every mapped reading, sonar and laser merged in stamp order (each
        laser batch in stamp order); refused readings are counted, never yielded."""
        plan, counts = self.plan, self.report.counts
        sonar = (SonarFeed(plan, self.sonar_lgm, counts["sonar"])
                 if plan.sonar_table is not None else None)
        sonar_total = 0 if sonar is None else sonar.stamp_ns.size
        scan_total = (plan.recording.channels[plan.laser_topic].message_count
                      if plan.laser_topic else 0)
        scans_done = 0
        if plan.laser_topic:
            laser = LaserFeed(plan, self.laser_lgm, counts["laser_scans"], counts["laser_beams"])
            batches = (plan.laser_scans if plan.laser_scans is not None  # read for the extent
                       else plan.recording.iter_scans(batch=SCAN_BATCH, topic=plan.laser_topic))
            for scans in batches:
                order = laser.load(scans)
                # the sonar readings due before each scan, found for the whole batch at once
                sonar_stops = (np.searchsorted(sonar.stamp_ns, scans.stamp_ns[order], "right")
                               if sonar is not None else ())
                for position, j in enumerate(order):
                    if sonar is not None:
                        yield from sonar.until(sonar_stops[position])
                    if laser.placed[j]:
                        yield int(scans.stamp_ns[j]), laser.updater(j)
                scans_done += scans.stamp_ns.size
                self._progress(scans_done + (sonar.next_row if sonar else 0),
                               scan_total + sonar_total)
        if sonar is not None:
            yield from sonar.until(sonar.stamp_ns.size)
        self._progress(scan_total + sonar_total, scan_total + sonar_total)
        cap = plan.config.readings_per_pose
        if cap is not None:
            self.report.notes.append(
                f"readings_per_pose {cap}: {sonar.cap.capped if sonar else 0} sonar readings "
                f"and {laser.cap.capped if plan.laser_topic else 0} laser scans beyond it at "
                "one pose were not mapped")

    def _progress(self, done: int, total: int) -> None:
        if self.progress is not None:
            self.progress(done, total)


Layer = tuple[np.ndarray, np.ndarray]


def derive_layers(sonar: Layer, laser: Layer, config: BuildConfig, preset: FilterPreset,
                  names: tuple[str, ...]) -> dict[str, Layer]:
    """(prob, known) of each grid of ``names`` from the two LGMs (the paper's Figure 3): the
    dedicated filters (eq. 10, 11) and their fusion, and the baselines (eq. 1 reconstructions,
    ``analysis.conventional``)."""
    def fused(sonar_prob: np.ndarray, laser_prob: np.ndarray) -> Layer:
        return fuse(sonar_prob, sonar[1], laser_prob, laser[1], config.fusion,
                    sonar_trust=tuple(config.sonar_trust), laser_trust=tuple(config.laser_trust))

    def baseline(which: str) -> Layer:
        if which == "laser-confirmed":
            return conventional_map(*sonar, *laser, config.conventional)
        return fused(common_threshold_lgm(*sonar, config.conventional),
                     common_threshold_lgm(*laser, config.conventional))

    layers: dict[str, Layer] = {"sonar": sonar, "laser": laser}
    if {"df_sonar", "df_laser", "fused"} & set(names):
        df_sonar = apply_filter(sonar[0], preset.sonar, sonar[1])
        df_laser = apply_filter(laser[0], preset.laser, laser[1])
        layers.update(df_sonar=(df_sonar, sonar[1]), df_laser=(df_laser, laser[1]),
                      fused=fused(df_sonar, df_laser))
    if "conventional" in names:
        layers["conventional"] = baseline(config.conventional_baseline)
    for name, which in BASELINE_GRIDS.items():
        if name in names:
            layers[name] = (layers["conventional"] if "conventional" in layers
                            and which == config.conventional_baseline else baseline(which))
    return layers


def iter_build(recording: Recording | str | os.PathLike[str] | BuildPlan,
               config: BuildConfig | None = None,
               progress: ProgressCallback | None = None) -> MapBuild:
    """The build as an iterator of ``Snapshot`` s (see ``BuildConfig.snapshot``); the returned
    ``MapBuild`` also carries ``plan`` and ``report``. Raises DflogError before any reading is
    applied when the recording or the configuration cannot be built. ``progress(done, total)``
    is called as readings are consumed."""
    plan = recording if isinstance(recording, BuildPlan) else plan_build(recording, config)
    return MapBuild(plan, progress)
