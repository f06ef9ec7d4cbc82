"""Checked reading of TOML configuration files: the syntax (``parse_toml``) and typed access to
the keys (``TomlChecker``), every problem a ``ConfigError`` naming the file and the key path
(``sonar[3].beta_deg``). The rig, blueprint, table-mapping and Table 1 sample readers subclass
or use it, so all of them report problems the same way.
"""

from __future__ import annotations

import math
import tomllib
from typing import Any

from dflog.errors import ConfigError


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """TOML text as a dict; a syntax error becomes a ConfigError naming ``source`` and the line."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{source}: TOML syntax error: {error}") from error


class TomlChecker:
    """Typed access to a parsed TOML document; errors name ``source`` and the key path.

    A reader of one kind of file subclasses it with its own checks.
    """

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key_path: str, problem: str) -> ConfigError:
        return ConfigError(f"{self.source}: {key_path}: {problem}")

    def table(self, document: dict[str, Any], key: str, path: str) -> dict[str, Any]:
        if key not in document:
            raise self.fail(path, "missing table")
        value = document[key]
        if not isinstance(value, dict):
            raise self.fail(path, f"expected a table, got {type(value).__name__}")
        return value

    def tables(self, document: dict[str, Any], key: str) -> list[dict[str, Any]]:
        """An optional array of tables ``[[key]]`` (empty when absent)."""
        value = document.get(key, [])
        if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
            raise self.fail(key, f"expected an array of tables [[{key}]]")
        return value

    def check_keys(self, table: dict[str, Any], path: str, required: set[str],
                   optional: frozenset[str] | set[str] = frozenset()) -> None:
        """Reject keys outside ``required | optional`` and missing required ones (``path`` ""
        is the document's top level)."""
        def where(key: str) -> str:
            return f"{path}.{key}" if path else key
        for key in table:
            if key not in required | optional:
                allowed = ", ".join(sorted(required | optional))
                raise self.fail(where(key), f"unknown key (expected one of: {allowed})")
        for key in sorted(required):
            if key not in table:
                raise self.fail(where(key), "missing key")

    def string(self, table: dict[str, Any], key: str, path: str) -> str:
        value = table[key]
        if not isinstance(value, str) or not value:
            raise self.fail(f"{path}.{key}", f"expected a non-empty string, got {value!r}")
        return value

    def choice(self, table: dict[str, Any], key: str, path: str, allowed: tuple[str, ...]) -> str:
        value = table[key]
        if value not in allowed:
            raise self.fail(f"{path}.{key}",
                            f"expected one of {', '.join(map(repr, allowed))}, got {value!r}")
        return value

    def number(self, table: dict[str, Any], key: str, path: str) -> float:
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(
                value):
            raise self.fail(f"{path}.{key}", f"expected a finite number, got {value!r}")
        return float(value)

    def positive(self, table: dict[str, Any], key: str, path: str) -> float:
        value = self.number(table, key, path)
        if value <= 0:
            raise self.fail(f"{path}.{key}", f"expected a number > 0, got {value!r}")
        return value

    def integer(self, table: dict[str, Any], key: str, path: str, minimum: int = 0) -> int:
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self.fail(f"{path}.{key}", f"expected an integer >= {minimum}, got {value!r}")
        return value
