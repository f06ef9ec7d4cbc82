"""The shipped environments (``recordings/<name>/blueprint.toml``), and the names the simulator
takes for a room: a shipped name, ``random:SEED`` or a blueprint file.

The repository's top-level ``recordings/`` folder is the source of truth for the blueprints, the
sample recordings beside them and ``paper-study.toml``. A wheel carries copies of the blueprints
and the study spec only, as this package's ``recordings/`` resource (pyproject.toml maps them
there), so the megabytes of sample recordings stay out of it. ``RECORDINGS`` is the one place
every command finds these files: the package's copy when installed from a wheel, else the
repository's folder (a checkout, where the package has no copy). Whatever reads a sample
recording from it must do without one when installed.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import TYPE_CHECKING

from dflog.errors import ConfigError
from dflog.world.files import check_regular, package_path

if TYPE_CHECKING:
    from dflog.world.blueprint import Blueprint

BLUEPRINT_FILE = "blueprint.toml"
BLUEPRINT_SUFFIXES = (".toml", ".yaml", ".yml")
GENERATED_PREFIX = "random:"  # random:SEED, a room of dflog.world.generated
_SEED = re.compile(r"[0-9]+")
_FOLDER = "recordings"


def _recordings_folder() -> tuple[Path, bool]:
    """The folder of the shipped blueprints and study spec, and whether it is the wheel's copy
    inside this package rather than the checkout's top-level folder."""
    packaged = package_path("dflog.world", _FOLDER)
    if packaged.is_dir():
        return packaged, True
    return Path(__file__).resolve().parents[2] / _FOLDER, False


# PACKAGED: dflog runs from an installed wheel, whose RECORDINGS has no sample recordings.
RECORDINGS, PACKAGED = _recordings_folder()
STUDY_SPEC = RECORDINGS / "paper-study.toml"  # the study behind the README's results


def shipped_environments() -> list[str]:
    """Names of the environments that ship a blueprint (``env1`` ... ``env6``), sorted."""
    if not RECORDINGS.is_dir():
        return []
    return sorted(d.name for d in RECORDINGS.iterdir() if (d / BLUEPRINT_FILE).is_file())


def resolve_environment(name_or_path: str | os.PathLike[str]) -> Path:
    """The blueprint file of a shipped environment name, or a given .toml/.yaml blueprint path."""
    return _blueprint_file(name_or_path, "")


def environment_blueprint(name_or_path: str | os.PathLike[str]) -> tuple[Blueprint, str]:
    """The blueprint of a shipped environment, of ``random:SEED`` (the generated room of SEED,
    an integer >= 0) or of a .toml/.yaml file, and where it came from (the file, or the name of
    a generated room) for messages. ConfigError for anything else."""
    where = _resolve(name_or_path)
    if isinstance(where, int):
        from dflog.world.generated import generated_blueprint  # numpy loads with a room

        return generated_blueprint(where), str(name_or_path)
    from dflog.world.blueprint import load_blueprint

    return load_blueprint(where), str(where)


def check_environment(name_or_path: str | os.PathLike[str]) -> None:
    """Refuse (ConfigError) what ``environment_blueprint`` refuses, without drawing a room or
    reading a blueprint, so a rig's check stays light."""
    _resolve(name_or_path)


def _resolve(name_or_path: str | os.PathLike[str]) -> int | Path:
    """The seed of a generated room, or the blueprint file of a shipped name or a path."""
    text = str(name_or_path)
    if text.startswith(GENERATED_PREFIX):
        seed = text[len(GENERATED_PREFIX):]
        if not _SEED.fullmatch(seed):
            raise ConfigError(f"environment {text!r}: expected {GENERATED_PREFIX}SEED with SEED "
                              f"an integer >= 0 (a generated room), e.g. {GENERATED_PREFIX}7")
        return int(seed)
    return _blueprint_file(name_or_path, f", {GENERATED_PREFIX}SEED (a generated room)")


def _blueprint_file(name_or_path: str | os.PathLike[str], also: str) -> Path:
    """The blueprint file of a shipped name or a path; ``also`` adds to what the error expects."""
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
                      f"{', '.join(known) or '(none shipped)'}{also} or a .toml/.yaml "
                      "blueprint path")
