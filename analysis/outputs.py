"""What a build produces, and writing it: map_server YAML + PGM, NumPy arrays, a derived MCAP
with one ``nav_msgs/msg/OccupancyGrid`` channel per grid, and a summary JSON.

The map_server files are trinary by dflog's own decision rule, the one the metrics use: a known
cell is free when P < 0.5 and occupied when P > 0.5; P = 0.5 and cells without evidence are
unknown. Percent thresholds (map_server's 0.196 and 0.65 applied to P) would call every free
cell of a grid only the sonar saw unknown, since the sonar's trust bounds keep it at 0.2 or
more; the rule here does not depend on the bounds a grid's probabilities live in
(docs/python-api.md, "The files of a build").

Every writer here is deterministic: the same grids give the same bytes (no wall clock, no
machine paths).
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dflog.errors import DflogError
from dflog.recording.contract import grid_topic
from dflog.recording.messages import OccupancyGrid
from dflog.recording.writer import RecordingWriter
from dflog.world.blueprint import FREE, OCCUPIED, UNKNOWN, GridFrame, MapGrid, save_map_server

GRIDS_MCAP = "grids.mcap"
GRID_SUFFIXES = (".yaml", ".pgm", ".prob.npy", ".known.npy", ".npz")  # the files of one grid
SUMMARY_JSON = "summary.json"
MAP_FRAME = "map"
# A known cell above this probability is occupied, below it free (analysis.metrics' rule).
DECISION_THRESHOLD = 0.5


@dataclass(frozen=True)
class ProbabilityGrid:
    """A map: P(occupied) per cell (float64 [H, W], 0.5 = never observed), the cells with
    evidence, and where the grid lies (row 0 at ``frame.origin_y``, as ``MapGrid``)."""

    prob: np.ndarray
    known: np.ndarray
    frame: GridFrame

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(left, right, bottom, top) in metres, for ``imshow(grid.prob, origin="lower",
        extent=grid.extent)``: row 0 at the bottom, every cell its true size."""
        return self.frame.extent

    def occupancy(self) -> np.ndarray:
        """int8 [H, W] in ROS terms: percent occupied (0..100), -1 where nothing is known."""
        percent = np.rint(np.clip(self.prob, 0.0, 1.0) * 100.0).astype(np.int8)
        return np.where(self.known, percent, np.int8(UNKNOWN))

    def to_map_grid(self) -> MapGrid:
        """The grid as a ``MapGrid`` of percentages (percent occupied, -1 unknown)."""
        f = self.frame
        return MapGrid(self.occupancy(), f.resolution, f.origin_x, f.origin_y)

    def trinary(self) -> MapGrid:
        """The grid decided cell by cell, as the map_server files hold it: ``FREE`` where known
        and P < 0.5, ``OCCUPIED`` where known and P > 0.5, ``UNKNOWN`` elsewhere (P = 0.5
        decides nothing)."""
        data = np.full(self.prob.shape, UNKNOWN, np.int8)
        data[self.known & (self.prob < DECISION_THRESHOLD)] = FREE
        data[self.known & (self.prob > DECISION_THRESHOLD)] = OCCUPIED
        f = self.frame
        return MapGrid(data, f.resolution, f.origin_x, f.origin_y)

    def message(self, stamp_ns: int, frame_id: str = MAP_FRAME) -> OccupancyGrid:
        """The grid as a ``nav_msgs/msg/OccupancyGrid`` in ``frame_id`` (the frame of the poses
        it was built from) at ``stamp_ns``."""
        f = self.frame
        return OccupancyGrid(stamp_ns=stamp_ns, frame_id=frame_id, map_load_time_ns=stamp_ns,
                             resolution=f.resolution, width=f.width, height=f.height,
                             origin_x=f.origin_x, origin_y=f.origin_y, origin_z=0.0,
                             origin_qx=0.0, origin_qy=0.0, origin_qz=0.0, origin_qw=1.0,
                             data=self.occupancy().reshape(-1))


def grid_files(out_dir: Path, name: str) -> list[Path]:
    """The files of grid ``name`` in ``out_dir``: ``<name>.yaml`` + ``.pgm`` (map_server),
    ``<name>.prob.npy`` (float32 probabilities), ``<name>.known.npy`` (bool mask) and
    ``<name>.npz`` (``grid_arrays``)."""
    return [out_dir / f"{name}{suffix}" for suffix in GRID_SUFFIXES]


def grid_arrays(grid: ProbabilityGrid) -> dict[str, np.ndarray]:
    """What ``<grid>.npz`` holds: ``prob`` float64 [H, W], ``known`` bool [H, W] and the frame,
    each a 0-d array: ``origin_x``, ``origin_y``, ``resolution`` (m), ``width``, ``height``
    (cells) and ``row0`` = ``"bottom"`` (row 0 lies at ``origin_y``, y grows with the row)."""
    f = grid.frame
    return {"prob": np.asarray(grid.prob, np.float64), "known": np.asarray(grid.known, bool),
            "origin_x": np.float64(f.origin_x), "origin_y": np.float64(f.origin_y),
            "resolution": np.float64(f.resolution), "width": np.int64(f.width),
            "height": np.int64(f.height), "row0": np.str_("bottom")}


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``arrays`` as an uncompressed ``.npz`` that ``numpy.load`` reads without pickles.
    ``numpy.savez`` stamps each member with the wall clock; here every member has the zip
    format's earliest date, so the same arrays give the same bytes."""
    try:
        with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as archive:
            for key, array in arrays.items():
                buffer = io.BytesIO()
                np.lib.format.write_array(buffer, np.asanyarray(array), allow_pickle=False)
                archive.writestr(zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0)),
                                 buffer.getvalue())
    except OSError as error:
        raise DflogError(f"{path}: cannot write the grid ({error.strerror})") from error


def write_grid_files(out_dir: Path, name: str, grid: ProbabilityGrid) -> list[Path]:
    """Write the ``grid_files`` of ``grid``; returns them."""
    yaml_path, _, prob_path, known_path, npz_path = files = grid_files(out_dir, name)
    # Pixels 254 / 0 / 205 with map_server's default thresholds (0.196, 0.65), which read
    # them back as free / occupied / unknown exactly (p = 1/255, 1 and 50/255 = 0.19608).
    save_map_server(grid.trinary(), yaml_path)
    for path, array in ((prob_path, grid.prob.astype(np.float32)),
                        (known_path, grid.known.astype(bool))):
        try:
            np.save(path, array)
        except OSError as error:
            raise DflogError(f"{path}: cannot write the grid ({error.strerror})") from error
    write_npz(npz_path, grid_arrays(grid))
    return files


def write_snapshot(writer: RecordingWriter, stamp_ns: int, grids: dict[str, ProbabilityGrid],
                   frame_id: str = MAP_FRAME) -> None:
    """One snapshot: each grid on ``/grid/<name>`` in ``frame_id`` at the snapshot's recording
    time, in name order so that the file's bytes are stable."""
    for name in sorted(grids):
        writer.write(grid_topic(name), grids[name].message(stamp_ns, frame_id), stamp_ns)


def write_summary(path: Path, summary: dict[str, Any]) -> Path:
    """The summary as sorted, indented JSON (NaN written as null)."""
    try:
        path.write_text(json.dumps(_json_safe(summary), indent=2, sort_keys=True) + "\n",
                        encoding="utf-8")
    except OSError as error:
        raise DflogError(f"{path}: cannot write the summary ({error.strerror})") from error
    return path


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value
