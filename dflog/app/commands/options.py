"""The map-building options that `dflog build`, `view`, `metrics` and `tune` share.

A flag whose dest is a ``BuildConfig`` key defaults to None ("not given"): the build's value is
then the ``--config BUILD.toml`` file's, else ``BuildConfig``'s default (``config_from_args``).
So a flag given in other units than its key (degrees for a key in radians) takes another dest
(``..._deg``) and its command converts it into ``fixed`` keys; a non-None default would always
override the file.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import types
import typing
from pathlib import Path
from typing import Any

from analysis.build.config import DEFAULT_BASELINE, SNAPSHOT_MODES, BuildConfig, check_config
from analysis.readings import BASELINES, DEFAULT_FUSION, DEFAULT_PRESET, FUSION_RULES
from dflog.errors import ConfigError, DflogError, RecordingError
from dflog.world.files import check_not_special
from dflog.world.rig import parse_toml, read_text


def add_map_options(parser: argparse.ArgumentParser) -> None:
    """--resolution, --filter-preset, --fusion and --conventional-baseline, and the --config
    options."""
    parser.add_argument("--resolution", type=float, metavar="M",
                        help=f"cell size in metres (default {BuildConfig.resolution:g})")
    parser.add_argument("--filter-preset", metavar="paper|paper-as-printed|FILE.toml",
                        help=f"dedicated filter preset (default {DEFAULT_PRESET})")
    parser.add_argument("--fusion", choices=FUSION_RULES,
                        help=f"how the filtered LGMs are fused (default {DEFAULT_FUSION})")
    parser.add_argument("--conventional-baseline", choices=BASELINES,
                        help="which eq. 1 reconstruction the conventional grid holds "
                             f"(default {DEFAULT_BASELINE})")
    add_config_options(parser)


def add_config_options(parser: argparse.ArgumentParser) -> None:
    """--config BUILD.toml, --clamp and --pose-topic."""
    parser.add_argument("--config", type=Path, metavar="BUILD.toml",
                        help="any BuildConfig keys from a TOML file (docs/build-config.md); "
                             "flags given with it override its keys")
    parser.add_argument("--clamp", type=float, nargs=2, metavar=("P_MIN", "P_MAX"),
                        help="clamp the LGMs' probabilities to [P_MIN, P_MAX] (default: "
                             "unclamped, as the paper)")
    parser.add_argument("--pose-topic", metavar="TOPIC",
                        help="the poses to map with (default: the rig's odometry topic; "
                             "/pose/truth for the simulator's ground truth)")


def snapshot_argument(text: str) -> str | float:
    """argparse type of --snapshot: a mode of SNAPSHOT_MODES or a period in seconds (> 0)."""
    if text in SNAPSHOT_MODES:
        return text
    try:
        seconds = float(text)
    except ValueError:
        seconds = math.nan
    if not (math.isfinite(seconds) and seconds > 0):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected {', '.join(SNAPSHOT_MODES)} or a period in seconds (> 0)")
    return seconds


def check_recording_inputs(items: list[str]) -> None:
    """Refuse a FIFO, device or socket named among the recordings of ``metrics`` or ``tune``
    (RecordingError, naming what it is) before anything is searched or built."""
    for item in items:
        check_not_special(Path(item), "recording (.mcap file)", RecordingError)


# ---------------------------------------------------------------------------------------------
# --config BUILD.toml: any BuildConfig key, validated by name (docs/build-config.md)


def build_options(args: argparse.Namespace, **fixed: Any) -> dict[str, Any]:
    """The BuildConfig keys of a command: ``--config``'s, then every flag whose dest is a
    BuildConfig key and that was given (not None), then ``fixed``."""
    options = load_build_options(args.config) if getattr(args, "config", None) else {}
    for key in (f.name for f in dataclasses.fields(BuildConfig)):
        value = getattr(args, key, None)
        if value is not None:
            options[key] = tuple(value) if isinstance(value, list) else value
    return options | fixed


def config_from_args(args: argparse.Namespace, **fixed: Any) -> BuildConfig:
    """``BuildConfig(**build_options(args, **fixed))``."""
    return BuildConfig(**build_options(args, **fixed))


def load_build_config(path: str | os.PathLike[str]) -> BuildConfig:
    """The BuildConfig a BUILD.toml file describes (the keys it leaves out keep defaults)."""
    return BuildConfig(**load_build_options(path))


def load_build_options(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A BUILD.toml file's keys as BuildConfig keyword arguments, each validated by name and
    type, and the whole by ``check_config``; errors name the file and the key."""
    source = str(path)
    document = parse_toml(read_text(Path(path), "build configuration"), source)
    values = _dataclass_values(BuildConfig, document, source, "")
    try:
        check_config(BuildConfig(**values))
    except DflogError as error:
        raise ConfigError(f"{source}: {error}") from None
    return values


def _dataclass_values(cls: type, table: dict[str, Any], source: str, prefix: str,
                      ) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key not in names:
            raise ConfigError(f"{source}: {prefix}{key}: unknown key (expected one of: "
                              f"{', '.join(names)})")
        values[key] = _typed(hints[key], value, source, f"{prefix}{key}")
    return values


def _typed(hint: Any, value: Any, source: str, where: str) -> Any:
    """``value`` (parsed TOML) as the type ``hint`` names; ConfigError naming ``where``."""
    origin, arguments = typing.get_origin(hint), typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(f"{source}: {where}: expected a table, got {value!r}")
        fields = _dataclass_values(hint, value, source, f"{where}.")
        try:
            return hint(**fields)
        except DflogError as error:
            raise ConfigError(f"{source}: {where}: {error}") from None
    if origin in (types.UnionType, typing.Union):
        for option in (a for a in arguments if a is not type(None)):
            try:
                return _typed(option, value, source, where)
            except DflogError:
                continue
        raise ConfigError(f"{source}: {where}: expected {_describe(hint)}, got {value!r}")
    if origin is typing.Literal:
        if value not in arguments:
            raise ConfigError(f"{source}: {where}: expected one of "
                              f"{', '.join(map(repr, arguments))}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list) or len(value) != len(arguments):
            raise ConfigError(f"{source}: {where}: expected {_describe(hint)}, got {value!r}")
        return tuple(_typed(a, v, source, f"{where}[{i}]")
                     for i, (a, v) in enumerate(zip(arguments, value, strict=True)))
    expected = _describe(hint)
    if (hint is bool and isinstance(value, bool)) or (hint is str and isinstance(value, str)):
        return value
    if hint is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if hint is float and isinstance(value, int | float) and not isinstance(value, bool) \
            and math.isfinite(value):
        return float(value)
    raise ConfigError(f"{source}: {where}: expected {expected}, got {value!r}")


def _describe(hint: Any) -> str:
    names = {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}
    if hint in names:
        return names[hint]
    if typing.get_origin(hint) is tuple:
        return f"a list of {len(typing.get_args(hint))} numbers"
    options = [a for a in typing.get_args(hint) if a is not type(None)]
    return " or ".join(_describe(a) for a in options) if options else str(hint)
