"""The whole pipeline on the shipped sample data, no hardware needed.

1. makes a recording of environment #1 (the simulator's stop-and-go session, or with --emulated
   the real drivers reading device emulators on pseudo-terminals),
2. shows its `dflog info`,
3. rebuilds the sonar and laser LGMs, the conventional map, the dedicated-filter maps and the
   fused map, scores each against the blueprint and prints the Table 1 samples,
4. writes the Rerun view, and tells you how to open it and what to run next.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING

from dflog.errors import DflogError

if TYPE_CHECKING:
    from dflog.world.blueprint import Blueprint

ENVIRONMENT = "env1"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("dflog-demo"), metavar="DIR",
                        help="where to put the files (default: ./dflog-demo)")
    parser.add_argument("--seed", type=int, default=1, help="simulator seed (default: 1)")
    parser.add_argument("--emulated", action="store_true",
                        help="record through the real drivers from device emulators on "
                             "pseudo-terminals instead of simulating directly")
    parser.add_argument("--duration", type=float, default=20.0, metavar="S",
                        help="length of the --emulated session in seconds (default: 20)")


def _heading(text: str) -> None:
    print(f"\n== {text} " + "=" * max(0, 74 - len(text)))


def _print_table1(grids: dict, blueprint: Blueprint, recording: str) -> None:
    """The paper's Table 1 for the blueprint's sample blocks: conventional against DF (fused)."""
    from analysis.table1 import table1_rows

    rows = table1_rows(recording, blueprint.name, grids["conventional"].prob,
                       grids["fused"].prob, grids["fused"].frame, blueprint.samples,
                       blueprint.frame)
    truth = {block.name: block.truth for block in blueprint.samples}
    print("\nTable 1 (the paper's layout) over the blueprint's sample blocks:")
    print(f"{'sample':<8}{'truth':<10}{'cells':>6}   {'Stepan mean / std':>18}   "
          f"{'DF mean / std':>14}")
    for row in rows:
        print(f"{row['sample']:<8}{truth[row['sample']]:<10}{row['total_cells']:>6}   "
              f"{row['conventional_mean']:>9.2f} / {row['conventional_std']:<6.3f}   "
              f"{row['df_mean']:>6.2f} / {row['df_std']:<6.3f}")


def _next_steps(recording: Path, rrd: Path) -> list[tuple[str, str]]:
    """What to run next, and what each does. In a checkout the commands go through ``uv run``
    and read the repository's sample recordings; an installed wheel has neither, so its steps
    use ``dflog`` and the viewer it brings, and the study spec inside the package, whose rooms
    the study simulates."""
    from dflog.world.environments import PACKAGED, STUDY_SPEC

    if PACKAGED:
        return [(f"dflog view {recording} --spawn", "open the view in the native viewer"),
                (f"dflog view {recording} --serve", "or in a browser"),
                (f"dflog study {STUDY_SPEC} --out study/",
                 "the paired study behind the README's results (simulates its rooms)"),
                ("dflog simulate env2 --out env2.mcap --duration 600", "a 10-minute drive"),
                ("dflog --help", "every command")]
    return [(f"uv run rerun {rrd}", "open the view in the native viewer"),
            (f"uv run dflog view {recording} --serve", "or in a browser"),
            ("uv run dflog metrics recordings/ --out table1.md",
             "Table 1 and blueprint metrics, all six rooms"),
            ("uv run dflog study recordings/paper-study.toml --out study/",
             "the paired study behind the README's results"),
            ("uv run dflog simulate env2 --out env2.mcap --duration 600", "a 10-minute drive"),
            ("uv run dflog --help", "every command")]


def run(args: argparse.Namespace) -> int:
    from analysis.rebuild import BuildConfig, build_maps
    from dflog.app.commands import info
    from dflog.recording.reader import open_recording
    from dflog.world.output_files import make_output_folder

    if not 0 < args.duration < math.inf:
        raise DflogError(f"--duration {args.duration:g}: expected a positive, finite number of "
                         "seconds")
    out = make_output_folder(args.out)
    started = time.perf_counter()

    _heading(f"1. a recording of environment #1 ({ENVIRONMENT})")
    if args.emulated:
        from recorders.session import record_emulated

        recording = record_emulated(out / f"{ENVIRONMENT}-emulated.mcap", args.duration,
                                    force=True)
        print(f"recorded {recording} through the SCIP 2.0, MaxSonar and odometry drivers "
              f"from emulators on pseudo-terminals")
    else:
        from recorders.sim.session import simulate

        summary = simulate(ENVIRONMENT, out / f"{ENVIRONMENT}.mcap", seed=args.seed,
                           stations=True, force=True)
        recording = summary.path
        print(f"simulated {summary.stations} stop-and-go stations, "
              f"{summary.duration_s:.0f} s of recording -> {recording}")

    _heading("2. dflog info")
    rec = open_recording(recording)
    print(info.render(info.summarise(rec)))

    _heading("3. the maps, rebuilt per the paper's equations")
    maps_dir = out / "maps"
    result = build_maps(rec, BuildConfig(), maps_dir, force=True)
    report = result.report
    print(f"{report.frame.width} x {report.frame.height} cells at "
          f"{report.frame.resolution:g} m; {report.steps} readings mapped")
    print(f"{'grid':<14}{'known cells':>12}  MATCH against the blueprint (bits/cell, 1 = perfect)")
    for name, grid in result.grids.items():
        score = result.match.get(name)
        shown = "-" if score is None else f"{score:+.3f}"
        print(f"{name:<14}{int(grid.known.sum()):>12}  {shown}")
    if rec.blueprint is not None:
        _print_table1(result.grids, rec.blueprint, recording.stem)

    _heading("4. the Rerun view")
    from analysis.view import write_view

    view = write_view(rec, out / f"{recording.stem}.rrd", force=True)
    rrd = view.out
    print(f"wrote {rrd}: the recording's raw readings and every grid after each of its "
          f"{view.snapshots} snapshots, side by side with the blueprint")
    for note in view.notes:
        print(f"  note: {note}")

    _heading(f"done in {time.perf_counter() - started:.0f} s; files in {out}/")
    files = [(str(recording), "the recording (ROS 2 MCAP: opens in Foxglove, Rerun, ROS 2)"),
             (f"{maps_dir}/", "each grid as map_server YAML + PGM, .npy and .npz; grids.mcap "
                              "over time"),
             (str(rrd), "the Rerun view")]
    steps = _next_steps(recording, rrd)
    width = max(len(path) for path, _ in files)
    for path, what in files:
        print(f"  {path:<{width}}  {what}")
    print("\nnext:")
    width = max(len(command) for command, _ in steps)
    for command, what in steps:
        print(f"  {command:<{width}}  {what}")
    return 0
