"""The shipped environments: ``recordings/<name>/blueprint.toml`` in the repository."""

from __future__ import annotations

import os
from pathlib import Path

from dflog.errors import ConfigError
from dflog.world.files import check_regular

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"
BLUEPRINT_FILE = "blueprint.toml"
BLUEPRINT_SUFFIXES = (".toml", ".yaml", ".yml")


def shipped_environments() -> list[str]:
    """Names of the environments that ship a blueprint (``env1`` ... ``env4``), sorted."""
    if not RECORDINGS.is_dir():
        return []
    return sorted(d.name for d in RECORDINGS.iterdir() if (d / BLUEPRINT_FILE).is_file())


def resolve_environment(name_or_path: str | os.PathLike[str]) -> Path:
    """The blueprint file of a shipped environment name, or a given .toml/.yaml blueprint path."""
    text = str(name_or_path)
    known = shipped_environments()
    if text in known:
        return RECORDINGS / text / BLUEPRINT_FILE
    path = Path(name_or_path)
    if path.suffix.lower() in BLUEPRINT_SUFFIXES:
        if not path.exists():
            raise ConfigError(f"{path}: no such blueprint file")
        check_regular(path, "blueprint file")
        return path
    raise ConfigError(f"unknown environment {text!r}: expected one of "
                      f"{', '.join(known) or '(none shipped)'} or a .toml/.yaml blueprint path")
