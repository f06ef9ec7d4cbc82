"""Draw the map panel of one recording as a PNG: every grid of the build side by side (the two
LGMs, both baselines, the dedicated-filtered LGMs and the fused DF map), with the blueprint's
walls outlined over each when the recording has a blueprint (the paper's Figures 4 and 5).

examples:
  dflog figure recordings/env1/env1.mcap --out env1.png
  dflog figure recordings/env1/env1.mcap --out env1.png --fusion layered
  dflog figure recordings/env1/env1.mcap --out env1.png --config my-build.toml
"""

from __future__ import annotations

import argparse
from pathlib import Path

from analysis.rebuild.config import BASELINE_GRIDS, GRID_NAMES
from dflog.app.commands.options import add_map_options, config_from_args
from dflog.errors import DflogError

# The panel's order: what goes in (the LGMs), the two baselines, the DF path.
PANEL = ("sonar", "laser", *BASELINE_GRIDS, "df_sonar", "df_laser", "fused")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, metavar="REC", help="the recording (.mcap)")
    parser.add_argument("--out", required=True, type=Path, metavar="FIG.png",
                        help="the PNG to write")
    parser.add_argument("--force", action="store_true", help="replace FIG.png if it exists")
    add_map_options(parser)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from analysis.align import blueprint_on
    from analysis.figures import map_panel, save_figure
    from analysis.rebuild.run import iter_build
    from dflog.recording.reader import open_recording
    from dflog.world.output_files import prepare_output_file

    if args.out.suffix.lower() != ".png":
        raise DflogError(f"--out {args.out}: expected a .png file")
    prepare_output_file(args.out, args.force)
    rec = open_recording(args.recording)
    config = config_from_args(args, snapshot="end")
    build = iter_build(rec, config)
    for _ in build:  # to the end
        pass
    grids = build.grids(tuple(dict.fromkeys((*GRID_NAMES, *BASELINE_GRIDS))))
    panel = {name: grids[name] for name in PANEL if name in grids}
    truth = (blueprint_on(rec.blueprint, build.frame) if rec.blueprint is not None
             else np.full((build.frame.height, build.frame.width), -1, np.int8))
    save_figure(map_panel(panel, truth, title=f"{rec.path.name}: fusion {config.fusion}, "
                                              f"preset {config.filter_preset}"), args.out)
    print(f"{args.out}: {len(panel)} grids of {rec.path.name}")
    return 0
