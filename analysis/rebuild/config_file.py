"""Build configurations from TOML: a BUILD.toml file (``--config`` of ``dflog build``,
``view``, ``metrics``, ``tune`` and ``study``) read into ``BuildConfig`` keyword arguments, each
key checked by name and by the type ``BuildConfig`` declares for it (``float``,
``tuple[float, float] | None``, a ``Literal``, the ``ConventionalParams`` table), and the whole
by ``check_config``. Every error is one ``ConfigError`` naming the file and the key
(docs/build-config.md).

Written here rather than with a validation library: the checks follow ``BuildConfig``'s own
annotations, so a new key is checked the moment it is declared, and the messages name TOML keys
the way every other dflog file reader does.
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from pathlib import Path
from typing import Any

from analysis.rebuild.config import BuildConfig, check_config
from dflog.errors import ConfigError, DflogError
from dflog.world.files import read_text
from dflog.world.toml_checker import parse_toml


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
