"""The map-building options that `dflog build`, `view` and `metrics` share."""

from __future__ import annotations

import argparse
import math

from analysis.build import SNAPSHOT_MODES, BuildConfig
from analysis.filters import DEFAULT_PRESET
from analysis.fusion import DEFAULT_FUSION, FUSION_RULES


def add_map_options(parser: argparse.ArgumentParser) -> None:
    """--resolution, --filter-preset and --fusion, with the build's defaults."""
    parser.add_argument("--resolution", type=float, default=BuildConfig.resolution, metavar="M",
                        help=f"cell size in metres (default {BuildConfig.resolution:g})")
    parser.add_argument("--filter-preset", default=DEFAULT_PRESET,
                        metavar="paper|paper-as-printed|FILE.toml",
                        help=f"dedicated filter preset (default {DEFAULT_PRESET})")
    parser.add_argument("--fusion", choices=FUSION_RULES, default=DEFAULT_FUSION,
                        help=f"how the filtered LGMs are fused (default {DEFAULT_FUSION})")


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
