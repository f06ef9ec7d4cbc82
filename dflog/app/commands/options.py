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
from pathlib import Path
from typing import Any

from analysis.options import BASELINES, DEFAULT_FUSION, DEFAULT_PRESET, FUSION_RULES
from analysis.rebuild.config import DEFAULT_BASELINE, SNAPSHOT_MODES, BuildConfig
from analysis.rebuild.config_file import load_build_options
from dflog.errors import RecordingError
from dflog.world.files import check_not_special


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
# --config BUILD.toml: any BuildConfig key, validated by name (analysis.rebuild.config_file)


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
