"""What the best possible maps score: the ceiling of every metric on a recording's room.

Two maps are scored against the blueprint put on the build's frame, with the observable faces
of the recording's views (``analysis.observable``):

- ``blueprint``: the reference map itself, P = 1 on every wall cell, 0 on free floor, 0.5 beyond
  the walls. No map built from sensors can know the inside of a wall, so this is the ceiling of
  a convention, not of mapping.
- ``observed``: what an ideal rig would map from the same poses: P = 1 on the observable
  faces, 0 on every other cell a ray crossed, 0.5 on the rest (wall interiors, the backs of
  obstacles, floor no sensor faced). This is the ceiling a real map can approach.

docs/metrics.md lists both for the shipped rooms; a test recomputes them, so the table cannot
drift from the code.
"""

from __future__ import annotations

import os

import numpy as np

from analysis.align import blueprint_on
from analysis.metrics import MetricOptions, blueprint_metrics
from analysis.observable import faces_only, observable, plan_views
from analysis.rebuild.plan import plan_build
from dflog.errors import RecordingError
from dflog.recording.reader import open_recording
from dflog.world.blueprint import OCCUPIED, UNKNOWN

PERFECT_MAPS = ("blueprint", "observed")
# The columns of docs/metrics.md's ceiling table: (column, metric, wall convention).
CEILING_COLUMNS = (
    ("boundary F k=0", "boundary_f_k0", "drawn"),
    ("boundary F k=1", "boundary_f_k1", "drawn"),
    ("F1 drawn", "f1", "drawn"),
    ("F1 faces", "f1", "faces"),
    ("MATCH clamped", "match_bits_clamped", "drawn"),
    ("MATCH clamped, faces", "match_bits_clamped", "faces"),
    ("Brier clamped", "brier_clamped", "drawn"),
)


def perfect_scores(path: str | os.PathLike[str]) -> dict[str, dict[str, float]]:
    """Per perfect map (``PERFECT_MAPS``), the ``CEILING_COLUMNS`` values on a recording with
    an attached blueprint, scored as a study scores (default clamp)."""
    recording = open_recording(path)
    if recording.blueprint is None:
        raise RecordingError(f"{path}: no blueprint attached: nothing to score against")
    plan = plan_build(recording)
    drawn = blueprint_on(recording.blueprint, plan.frame)
    seen = observable(drawn, plan.frame, plan_views(plan))
    truths = {"drawn": drawn, "faces": faces_only(drawn, seen.faces)}
    maps = {"blueprint": np.where(drawn == OCCUPIED, 1.0, np.where(drawn == UNKNOWN, 0.5, 0.0)),
            "observed": np.where(seen.faces, 1.0, np.where(seen.seen, 0.0, 0.5))}
    out: dict[str, dict[str, float]] = {}
    for name, prob in maps.items():
        known = prob != 0.5
        scores = {walls: blueprint_metrics(prob, known, truth, plan.frame.resolution,
                                           MetricOptions(), seen.faces)
                  for walls, truth in truths.items()}
        out[name] = {column: scores[walls][metric] for column, metric, walls in CEILING_COLUMNS}
    return out


def ceiling_table(paths: dict[str, str | os.PathLike[str]]) -> str:
    """The Markdown table of docs/metrics.md: one row per room and perfect map."""
    lines = ["| room | map | " + " | ".join(c for c, _, _ in CEILING_COLUMNS) + " |",
             "|---|---|" + "---:|" * len(CEILING_COLUMNS)]
    for room, path in paths.items():
        for name, values in perfect_scores(path).items():
            lines.append(f"| {room} | {name} | " + " | ".join(
                f"{values[c]:.3f}" for c, _, _ in CEILING_COLUMNS) + " |")
    return "\n".join(lines)
