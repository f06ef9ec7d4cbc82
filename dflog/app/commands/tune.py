"""Search one sensor's dedicated-filter bands (eq. 10 sonar, eq. 11 laser) against blueprints.

Each recording is built once; then coordinate descent over the band edges and outputs of the
chosen sensor's filter maximises the metric of the fused map against the recordings' blueprints.
The preset tuned on all recordings is written to --out, for `dflog build` and `dflog metrics`
--filter-preset FILE.toml; with two or more recordings, the report also scores each held-out
fold (leave-one-out, or --folds K) with the preset tuned without it, next to the base preset.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from analysis.options import (
    DEFAULT_FUSION,
    DEFAULT_PRESET,
    FUSION_RULES,
    SEARCH_EDGE_STEP,
    SEARCH_OUTPUT_STEP,
    SENSORS,
    TUNING_METRIC_NAMES,
)
from analysis.rebuild.config import BuildConfig, check_config
from dflog.app.commands.options import add_config_options, build_options, check_recording_inputs
from dflog.errors import DflogError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recordings", nargs="+", metavar="REC|DIR|GLOB",
                        help="recordings with blueprints: .mcap files, directories or globs")
    parser.add_argument("--sensor", required=True, choices=SENSORS,
                        help="whose dedicated filter to tune")
    parser.add_argument("--metric", choices=sorted(TUNING_METRIC_NAMES), default="match",
                        help="score of the fused map to maximise (default match)")
    parser.add_argument("--out", required=True, type=Path, metavar="PRESET.toml",
                        help="where to write the tuned preset")
    parser.add_argument("--force", action="store_true", help="replace PRESET.toml if it exists")
    parser.add_argument("--folds", type=int, metavar="K",
                        help="K-fold cross-validation (default: leave one recording out)")
    parser.add_argument("--base", metavar="NAME|FILE.toml",
                        help="preset to start from and compare with (default: --config's "
                             f"filter_preset, else {DEFAULT_PRESET})")
    parser.add_argument("--fusion", choices=FUSION_RULES,
                        help=f"fusion rule of the scored map (default {DEFAULT_FUSION})")
    parser.add_argument("--resolution", type=float, metavar="M",
                        help="grid cell size in metres (default: the build's)")
    parser.add_argument("--edge-step", type=float, default=SEARCH_EDGE_STEP,
                        help=f"band edge search step (default {SEARCH_EDGE_STEP:g})")
    parser.add_argument("--output-step", type=float, default=SEARCH_OUTPUT_STEP,
                        help=f"band output search step (default {SEARCH_OUTPUT_STEP:g})")
    add_config_options(parser)


def run(args: argparse.Namespace) -> int:
    from analysis.batch import collect_recordings
    from analysis.tune import (
        Scorer,
        SearchGrid,
        check_folds,
        load_case,
        preset_toml,
        tune_with_validation,
    )
    from dflog.recording.reader import open_recording
    from dflog.world.output_files import output_file, prepare_output_file

    if args.out.suffix != ".toml":
        raise DflogError(f"--out {args.out}: expected a .toml preset file")
    for name, step in (("--edge-step", args.edge_step), ("--output-step", args.output_step)):
        if not 0.0 < step <= 0.5:
            raise DflogError(f"{name} {step:g}: expected a step in (0, 0.5]")
    options = build_options(args)
    if args.base is not None or "filter_preset" not in options:
        options["filter_preset"] = args.base or DEFAULT_PRESET
    base = check_config(BuildConfig(**options))  # the base preset, loaded
    check_recording_inputs(args.recordings)
    prepare_output_file(args.out, args.force)
    paths, problems = collect_recordings(args.recordings)
    check_folds(len(paths), args.folds)
    for path in paths:  # every recording readable and with a blueprint before any is built
        if open_recording(path).blueprint is None:
            raise DflogError(f"{path}: no blueprint attached (blueprint.toml): nothing to tune "
                             "against")
    for _, message in problems:
        print(f"dflog tune: {message}", file=sys.stderr)
    cases = []
    for path in paths:
        print(f"dflog tune: building {path}", file=sys.stderr, flush=True)
        cases.append(load_case(path, options, args.sensor))
    fusion = options.get("fusion", DEFAULT_FUSION)
    report = tune_with_validation(cases, base, args.sensor, Scorer(args.metric, fusion),
                                  folds=args.folds,
                                  grid=SearchGrid(args.edge_step, args.output_step),
                                  name=args.out.stem)
    try:
        with output_file(args.out, args.force) as partial:
            partial.write_text(preset_toml(report.preset), encoding="utf-8")
    except OSError as error:
        raise DflogError(f"{args.out}: cannot write the preset ({error.strerror})") from None
    print(report.summary())
    print(f"preset written to {args.out}")
    return 0
