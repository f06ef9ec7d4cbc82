"""A whole build to its end: the final grids, MATCH against the blueprint, and the files of an
``out_dir`` build (map_server YAML + PGM and .npy per grid, every snapshot in ``grids.mcap``, a
summary JSON)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.align import check_compatible
from analysis.match import match_grids
from analysis.outputs import (
    GRID_SUFFIXES,
    GRIDS_MCAP,
    SUMMARY_JSON,
    ProbabilityGrid,
    grid_files,
    write_grid_files,
    write_snapshot,
    write_summary,
)
from analysis.rebuild.config import BASELINE_GRIDS, BuildConfig
from analysis.rebuild.run import BuildReport, MapBuild, ProgressCallback, iter_build
from dflog.errors import DflogError
from dflog.recording.reader import Recording
from dflog.recording.writer import RecordingWriter
from dflog.world.output_files import output_folder


@dataclass
class BuildResult:
    """The final grids, the report, and what was written (``out_dir`` builds only): the number of
    snapshots in ``grids.mcap``, the files, and the MATCH score of each grid when the recording
    has a blueprint; ``baseline_match`` is the MATCH of both baselines (``BASELINE_GRIDS``),
    whichever the ``conventional`` grid holds, so that every report shows both."""

    grids: dict[str, ProbabilityGrid]
    report: BuildReport
    snapshots_written: int = 0
    files: list[Path] = field(default_factory=list)
    match: dict[str, float] = field(default_factory=dict)
    baseline_match: dict[str, float] = field(default_factory=dict)


def build_maps(recording: Recording | str | os.PathLike[str], config: BuildConfig | None = None,
               out_dir: str | os.PathLike[str] | None = None,
               progress: ProgressCallback | None = None, force: bool = False) -> BuildResult:
    """Build every grid of a recording to its end (see ``iter_build``).

    With ``out_dir``, also write each final grid as map_server YAML + PGM and as .npy
    (probabilities and known mask), every snapshot to ``out_dir/grids.mcap`` and a summary JSON;
    the same input gives the same bytes. The files are written into a new folder beside
    ``out_dir`` that replaces it only when the build is complete, so a build that fails or is
    interrupted leaves no output and an earlier build as it was. An earlier build in
    ``out_dir`` is replaced only with ``force``; a folder holding other files is refused.
    """
    build = iter_build(recording, config, progress)
    rec, blueprint = build.recording, build.recording.blueprint
    if blueprint is not None:  # MATCH needs the blueprint on the grid: refuse now, not at the end
        reference = blueprint.frame
        check_compatible(reference, (reference.height, reference.width), build.frame)
    if out_dir is None:
        *_, final = build  # the build always ends with a snapshot of its final state
        return BuildResult(final.grids, build.report,
                           match=match_grids(final.grids, blueprint) if blueprint else {},
                           baseline_match=_baseline_match(build))
    out = _output_dir(out_dir, rec)
    with output_folder(out, force) as partial:
        result = _build_into(build, partial, [partial / GRIDS_MCAP])
    result.files = [out / path.name for path in result.files]
    return result


def _build_into(build: MapBuild, out: Path, files: list[Path]) -> BuildResult:
    """Run ``build`` writing every snapshot to ``files[0]`` (grids.mcap), then the final grids
    and the summary; every file is listed in ``files`` before it is written."""
    rec, blueprint = build.recording, build.recording.blueprint
    written = 0
    with RecordingWriter(files[0], session={"source": build.report.source,
                                            "derived_by": "dflog build",
                                            "config": json.dumps(build.config.to_dict(),
                                                                 sort_keys=True)},
                         rig_text=rec.rig.to_toml() if rec.rig else None,
                         blueprint=blueprint) as writer:
        for snapshot in build:  # the build always ends with a snapshot of its final state
            write_snapshot(writer, snapshot.stamp_ns, snapshot.grids, build.plan.pose_frame)
            written += 1
    grids = snapshot.grids
    match = match_grids(grids, blueprint) if blueprint is not None else {}
    result = BuildResult(grids, build.report, written, files, match, _baseline_match(build))
    for name, grid in grids.items():
        files += grid_files(out, name)
        write_grid_files(out, name, grid)
    files.append(out / SUMMARY_JSON)
    write_summary(files[-1], summary(result, build.config))
    return result


def _baseline_match(build: MapBuild) -> dict[str, float]:
    """MATCH of both baselines from the finished build's LGMs (empty without a blueprint)."""
    blueprint = build.recording.blueprint
    return match_grids(build.grids(tuple(BASELINE_GRIDS)), blueprint) if blueprint else {}


def summary(result: BuildResult, config: BuildConfig) -> dict[str, Any]:
    """What ``summary.json`` holds: configuration, report, per grid its evidence and MATCH, and
    the MATCH of both baselines."""
    grids = {name: {"known_cells": int(grid.known.sum()),
                    "mean_known_probability": float(grid.prob[grid.known].mean())
                    if grid.known.any() else float("nan"),
                    "match": result.match.get(name)}
             for name, grid in result.grids.items()}
    return {"config": config.to_dict(), "report": result.report.to_dict(), "grids": grids,
            "baseline_match": result.baseline_match,
            "snapshots_written": result.snapshots_written}


def _output_dir(out_dir: str | os.PathLike[str], rec: Recording) -> Path:
    """``out_dir``, its parents created, once it is known to hold nothing but a build's files
    (the whole folder is replaced)."""
    out = Path(out_dir)
    if rec.path.resolve() == (out / GRIDS_MCAP).resolve():
        raise DflogError(f"{out}: the output directory holds the source recording as "
                         f"{GRIDS_MCAP}: expected another directory (the source is never "
                         "overwritten)")
    if out.is_dir():
        foreign = sorted(path.name for path in out.iterdir() if not _built(path))
        if foreign:
            shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more"
                                               if len(foreign) > 5 else "")
            raise DflogError(f"{out}: holds files a build does not write ({shown}); a build "
                             "replaces its whole folder: expected a new folder, an empty one or "
                             "an earlier build's")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise DflogError(f"{out}: cannot create the output directory ({error.strerror})") \
            from error
    return out


def _built(path: Path) -> bool:
    """Whether ``path`` is a file a build writes (``grid_files`` of some grid, grids.mcap,
    summary.json)."""
    return path.is_file() and (path.name in (GRIDS_MCAP, SUMMARY_JSON)
                               or path.name.endswith(GRID_SUFFIXES))
