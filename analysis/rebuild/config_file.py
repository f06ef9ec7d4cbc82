"""Build configurations from TOML: a BUILD.toml file (``--config`` of ``dflog build``,
``view``, ``metrics``, ``tune`` and ``study``) read into ``BuildConfig`` keyword arguments, each
key checked by name and by the type ``BuildConfig`` declares for it (``float``,
``tuple[float, float] | None``, a ``Literal``, the ``ConventionalParams`` table), and the whole
by ``check_config``. Every error is one ``ConfigError`` naming the file and the key
(docs/build-config.md). A study spec's ``[base]`` and ``[[configuration]]`` tables are checked
by the same rules (``check_build_table``), so both readers word a bad key alike.

Written here rather than with a validation library: the checks follow ``BuildConfig``'s own
annotations, so a new key is checked the moment it is declared, and the messages name TOML keys
the way every other dflog file reader does.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import types
import typing
from collections.abc import Collection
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
    values = check_build_table(document, source)
    try:
        check_config(BuildConfig(**values))
    except DflogError as error:
        raise ConfigError(f"{source}: {error}") from None
    return values


def check_build_table(table: object, source: str, where: str = "",
                      other_keys: Collection[str] = (),
                      error: type[DflogError] = ConfigError) -> dict[str, Any]:
    """A parsed TOML table's keys as BuildConfig keyword arguments, each checked by name and
    by the type BuildConfig declares for it (the whole is ``check_config``'s to check).

    An error is one ``error`` naming ``source``, then ``where`` (the table, e.g.
    ``configuration 'x'``; empty for a whole BUILD.toml) and the key path:
    ``spec.toml: configuration 'x' conventional.t_occ: expected a finite number, got 'high'``.
    ``other_keys`` are the table's keys the caller reads itself: left out of the result, but
    named among the expected keys."""
    if not isinstance(table, dict):
        raise error(f"{source}: {where or 'the file'}: expected a table, got {table!r}")
    own = {key: value for key, value in table.items() if key not in other_keys}
    return _dataclass_values(BuildConfig, own, _Place(source, error, tuple(other_keys)),
                             f"{where} " if where else "")


@dataclasses.dataclass(frozen=True)
class _Place:
    """Where the values being checked come from: the file, the error to raise, and the keys
    its table holds besides BuildConfig's (named among the expected ones)."""

    source: str
    error: type[DflogError]
    other_keys: tuple[str, ...] = ()

    def fail(self, where: str, message: str) -> DflogError:
        """The error of ``where`` (a key path), to raise."""
        return self.error(f"{self.source}: {where}: {message}")


def _dataclass_values(cls: type, table: dict[str, Any], place: _Place, prefix: str,
                      ) -> dict[str, Any]:
    """The keys of ``table`` as ``cls``'s keyword arguments, each checked by name and type."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    # the caller's own keys sit beside the top-level table's, not a nested one's
    expected = [*place.other_keys, *names] if cls is BuildConfig else names
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key not in names:
            raise place.fail(f"{prefix}{_toml_key(key)}",
                             f"unknown key (expected one of: {', '.join(expected)})")
        values[key] = _typed(hints[key], value, place, f"{prefix}{key}")
    return values


def _toml_key(key: str) -> str:
    """``key`` as TOML writes it: bare, or quoted when it holds other characters (so that an
    error naming a key with a line break in it stays one line)."""
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _typed(hint: Any, value: Any, place: _Place, where: str) -> Any:
    """``value`` (parsed TOML) as the type ``hint`` names; an error naming ``where``."""
    origin, arguments = typing.get_origin(hint), typing.get_args(hint)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise place.fail(where, f"expected a table, got {value!r}")
        fields = _dataclass_values(hint, value, place, f"{where}.")
        try:
            return hint(**fields)
        except DflogError as error:
            raise place.fail(where, str(error)) from None
    if origin in (types.UnionType, typing.Union):
        for option in (a for a in arguments if a is not type(None)):
            try:
                return _typed(option, value, place, where)
            except DflogError:
                continue
        raise place.fail(where, f"expected {_describe(hint)}, got {value!r}")
    if origin is typing.Literal:
        if value not in arguments:
            raise place.fail(where, f"expected one of {', '.join(map(repr, arguments))}, got "
                                    f"{value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list) or len(value) != len(arguments):
            raise place.fail(where, f"expected {_describe(hint)}, got {value!r}")
        return tuple(_typed(a, v, place, f"{where}[{i}]")
                     for i, (a, v) in enumerate(zip(arguments, value, strict=True)))
    if (hint is bool and isinstance(value, bool)) or (hint is str and isinstance(value, str)):
        return value
    if hint is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if hint is float and isinstance(value, int | float) and not isinstance(value, bool) \
            and math.isfinite(value):
        return float(value)
    raise place.fail(where, f"expected {_describe(hint)}, got {value!r}")


def _describe(hint: Any) -> str:
    names = {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}
    if hint in names:
        return names[hint]
    if typing.get_origin(hint) is tuple:
        return f"a list of {len(typing.get_args(hint))} numbers"
    options = [a for a in typing.get_args(hint) if a is not type(None)]
    return " or ".join(_describe(a) for a in options) if options else str(hint)
