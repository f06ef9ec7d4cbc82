"""The public API takes ``str`` and any ``os.PathLike``, not only ``pathlib.Path``."""

from __future__ import annotations

import os
from pathlib import Path

from analysis.rebuild.config_file import load_build_config
from dflog.recording.reader import open_recording
from dflog.world.rig import load_rig
from recorders.importers.carmen import import_carmen
from recorders.importers.table import import_table, load_table_mapping

REPO = Path(__file__).resolve().parents[1]
MAPPING = REPO / "recorders" / "importers" / "examples" / "pioneer8" / "mapping.toml"


class Where(os.PathLike):
    """A path-like that is no pathlib.Path (as a project's own path type would be)."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __fspath__(self) -> str:
        return self.path


def test_str_and_path_like_arguments(tmp_path: Path) -> None:
    assert load_table_mapping(Where(MAPPING)).name == "pioneer8-example"
    import_table(Where(MAPPING), Where(tmp_path / "a.mcap"))
    import_table(str(MAPPING), str(tmp_path / "b.mcap"))
    assert open_recording(Where(tmp_path / "a.mcap")).sonar().equals(
        open_recording(str(tmp_path / "b.mcap")).sonar())
    assert load_rig(Where(REPO / "recorders" / "rigs" / "paper-robot.toml")).name == \
        "paper-robot"
    (tmp_path / "BUILD.toml").write_text("resolution = 0.2\n")
    assert load_build_config(Where(tmp_path / "BUILD.toml")).resolution == 0.2
    log = tmp_path / "log.gz"
    log.write_text("FLASER 2 1.0 1.0 0 0 0 0 0 0 1.0 host 1.0\n")
    summary = import_carmen(Where(log), Where(tmp_path / "c.mcap"))
    assert summary.written["/scan"] == 1
