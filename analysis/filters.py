"""The paper's dedicated filters (eq. 10 for the sonar LGM, eq. 11 for the laser LGM), as data.

A filter is an ordered list of bands; a band maps every probability strictly inside its open
interval (lower, upper) to ``output`` ("a > P < b" in the paper reads a < P < b). The first band
that matches wins, in the printed order; a probability no band matches is left unchanged
("otherwise"); cells never observed are left untouched.

Presets are TOML files in ``analysis/presets/``:

    name = "paper"
    description = "..."
    [[sonar]]          # one table per band, in order; lower / upper default to -inf / +inf
    lower = 0.76
    output = 1.0
    [[laser]]
    ...

``paper`` (the default) reads eq. 10's top band as P > .76 -> 1.0; ``paper-as-printed`` keeps the
printed 0.1 (almost certainly a misprint: see the interpretation notes).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dflog.errors import ConfigError, DflogError
from dflog.world.files import package_path, read_text

PRESET_DIR = package_path("analysis", "presets")
_BAND_KEYS = {"lower", "upper", "output"}
_PRESET_KEYS = {"name", "description", "sonar", "laser"}


@dataclass(frozen=True)
class Band:
    """Probabilities in the open interval (lower, upper) become ``output``."""

    lower: float
    upper: float
    output: float

    def contains(self, prob: np.ndarray) -> np.ndarray:
        """Mask of the probabilities strictly inside the band."""
        return (prob > self.lower) & (prob < self.upper)


@dataclass(frozen=True)
class FilterPreset:
    """A named pair of dedicated filters: sonar (eq. 10) and laser (eq. 11) bands, in order."""

    name: str
    sonar: tuple[Band, ...]
    laser: tuple[Band, ...]
    description: str = ""


def preset_names() -> list[str]:
    """The shipped presets."""
    return sorted(path.stem for path in PRESET_DIR.glob("*.toml"))


def load_preset(name_or_path: str) -> FilterPreset:
    """A shipped preset by name ("paper", "paper-as-printed") or a user preset from a .toml path.

    Bad files raise ``DflogError`` naming the file and the key.
    """
    text = str(name_or_path)
    if text.endswith(".toml") or "/" in text or "\\" in text:
        path = Path(text)
    else:
        path = PRESET_DIR / f"{text}.toml"
        if not path.is_file():
            raise ConfigError(f"filter preset {text!r}: unknown, expected one of "
                              f"{', '.join(preset_names())} or a .toml file")
    if not path.exists():
        raise ConfigError(f"{path}: filter preset file not found")
    try:
        data = tomllib.loads(read_text(path, "filter preset"))
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not a readable TOML filter preset ({error})") from None
    return parse_preset(data, str(path), default_name=path.stem)


def parse_preset(data: dict, source: str, default_name: str = "custom") -> FilterPreset:
    """A preset from parsed TOML ``data``; ``source`` names the file in errors."""
    unknown = sorted(set(data) - _PRESET_KEYS)
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]!r}, expected "
                          f"{', '.join(sorted(_PRESET_KEYS))}")
    name = data.get("name", default_name)
    description = data.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise ConfigError(f"{source}: key {key!r} must be a string")
    return FilterPreset(name, _parse_bands(data, "sonar", source),
                        _parse_bands(data, "laser", source), description)


def _parse_bands(data: dict, sensor: str, source: str) -> tuple[Band, ...]:
    tables = data.get(sensor, [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise ConfigError(f"{source}: key {sensor!r} must be an array of tables ([[{sensor}]])")
    bands = []
    for index, table in enumerate(tables):
        where = f"{source}: {sensor}[{index}]"
        unknown = sorted(set(table) - _BAND_KEYS)
        if unknown:
            raise ConfigError(f"{where}: unknown key {unknown[0]!r}, expected lower, upper, output")
        if "output" not in table:
            raise ConfigError(f"{where}: missing key 'output'")
        values = {}
        for key, default in (("lower", -math.inf), ("upper", math.inf), ("output", None)):
            value = table.get(key, default)
            if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
                raise ConfigError(f"{where}.{key}: {value!r}, expected a number")
            values[key] = float(value)
        if not values["lower"] < values["upper"]:
            raise ConfigError(f"{where}.upper: {values['upper']!r} is not above lower "
                              f"{values['lower']!r}, expected lower < upper")
        if not 0.0 <= values["output"] <= 1.0:
            raise ConfigError(f"{where}.output: {values['output']!r}, expected a probability "
                              "in [0, 1]")
        bands.append(Band(values["lower"], values["upper"], values["output"]))
    return tuple(bands)


def apply_filter(prob: np.ndarray, bands: tuple[Band, ...] | list[Band],
                 known: np.ndarray | None = None) -> np.ndarray:
    """The filtered copy of an LGM's probabilities (eq. 10 or 11): first matching band wins,
    unmatched values unchanged, cells where ``known`` is False untouched."""
    prob = np.asarray(prob, np.float64)
    if known is not None and np.shape(known) != prob.shape:
        raise DflogError(f"dedicated filter: known mask {np.shape(known)} does not match the "
                         f"grid {prob.shape}")
    out = prob.copy()
    pending = np.ones(prob.shape, bool) if known is None else np.asarray(known, bool).copy()
    for band in bands:
        hit = pending & band.contains(prob)
        out[hit] = band.output
        pending &= ~hit
    return out
