"""Run a declared experiment: configurations x recordings x metrics, with paired statistics.

The spec (TOML, layout in analysis/study.py and docs/study.md) names the configurations (sets of
build keys over a base), the recordings (files, folders, globs, shipped simulator rooms with a
list of seeds, generated rooms random:1..N), the metrics and how they are scored ([evaluation]:
clamp, wall convention, tie margins, the sensitivity sweep). Every (configuration, recording)
pair is built through the batch engine, in parallel or on a Dask cluster; configurations that
differ only after the LGMs share one build. Rooms are the unit of evidence: paired differences
average each room's seeds first and resample rooms. DIR receives:

  study.md                  what was compared and how it was scored, the headline table, the
                            paired verdicts, which verdicts hold across conventions, Table 1
  results.parquet, .csv     one row per configuration x recording x metric
  blocks.csv, summary.csv, pairs.csv, conventions.csv, sensitivity.parquet
  figures/*.png             map panels, the paired differences, Table 1's block means
  recordings/               the simulated rooms (kept: the same seed gives the same bytes, so a
                            second run reuses them; delete the folder after changing the
                            simulator)

The results are written beside the old ones and moved into place only when all are written: an
interrupted or failed study leaves DIR's earlier results as they were. A second study writing
into the same DIR is refused while the first runs.

A spec with an unknown key, configuration, grid, metric or room is refused before any build.

examples:
  dflog study recordings/paper-study.toml --out study/
  dflog study my.toml --out out/ --workers 4 --config my-build.toml
  dflog study my.toml --out out/ --cluster tcp://scheduler:8786
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import shlex
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

from analysis.rebuild.config_file import load_build_options
from dflog.app import interrupts
from dflog.errors import DflogError
from dflog.world.environments import RECORDINGS
from dflog.world.output_files import make_output_folder

if TYPE_CHECKING:
    from analysis.study import StudyOutcome
    from analysis.study_spec import StudySpec


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", type=Path, metavar="SPEC.toml", help="the study spec")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR",
                        help="folder for study.md, results, figures and simulated recordings")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                        help="local worker processes (default: one per core)")
    parser.add_argument("--cluster", metavar="tcp://HOST:PORT",
                        help="build on this Dask scheduler instead (needs dflog[cluster]); the "
                             "rooms are simulated locally into DIR, which the workers must see")
    parser.add_argument("--config", type=Path, metavar="BUILD.toml",
                        help="BuildConfig keys every configuration starts from, under the "
                             "spec's [base] (docs/build-config.md)")
    parser.add_argument("--no-figures", action="store_true", help="skip figures/")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def simulated_path(out: Path, room: str, seed: int) -> Path:
    """Where a room's recording of ``seed`` is: the shipped sample for seed 1 (REGENERATE.md:
    it is exactly that simulation), else DIR/recordings/ROOM-seedN.mcap (a generated room
    ``random:K`` as ``random-K``)."""
    shipped = RECORDINGS / room / f"{room}.mcap"
    if seed == 1 and shipped.is_file():
        return shipped
    return out / "recordings" / f"{room.replace(':', '-')}-seed{seed}.mcap"


def _simulate(room: str, path: str, seed: int) -> str:
    from recorders.sim.session import simulate

    simulate(room, path, seed=seed, stations=True)
    return path


def simulate_rooms(spec: StudySpec, out: Path, workers: int) -> list[str]:
    """The rooms' recordings, simulated (stop-and-go, the default rig) where missing."""
    wanted = [(room, seed, simulated_path(out, room, seed))
              for room in spec.rooms for seed in spec.seeds]
    wanted += [(room, seed, simulated_path(out, room, seed))
               for room in spec.generated for seed in spec.generated_seeds]
    missing = [(room, seed, path) for room, seed, path in wanted if not path.is_file()]
    if missing:
        make_output_folder(out / "recordings")
        started = time.perf_counter()
        if workers == 1 or len(missing) == 1:
            for room, seed, path in missing:
                interrupts.raise_noted()  # a Ctrl-C dropped on the way stops the study here
                _simulate(room, str(path), seed)
        else:
            from analysis.batch import quiet_on_interrupt

            spawn = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=min(workers, len(missing)), mp_context=spawn,
                                     initializer=quiet_on_interrupt) as pool:
                for future in [pool.submit(_simulate, room, str(path), seed)
                               for room, seed, path in missing]:
                    future.result()
        print(f"dflog study: simulated {len(missing)} recording(s) in "
              f"{time.perf_counter() - started:.1f} s", file=sys.stderr)
    return [str(path) for _, _, path in wanted]


def figure_recordings(spec: StudySpec, rooms: list[str], files: list[str]) -> list[str]:
    """One recording per shipped room (its first seed), the first generated room's and the
    first file."""
    shipped = len(spec.rooms) * len(spec.seeds)
    return rooms[:shipped:len(spec.seeds) or 1] + rooms[shipped:shipped + 1] + files[:1]


def write_figures(outcome: StudyOutcome, out: Path) -> list[str]:
    """figures/: a map panel per kept recording, the paired plot, the block means."""
    from analysis import figures

    folder = out / "figures"
    written = []
    for recording, (grids, truth) in outcome.grids.items():
        name = Path(recording).stem
        panel = figures.map_panel(grids, truth, title=f"{name}: the map of each "
                                  "configuration, blueprint walls in red")
        written.append(figures.save_figure(panel, folder / f"maps-{name}.png"))
    if outcome.pairs.height:
        written.append(figures.save_figure(figures.paired_plot(outcome.pairs),
                                           folder / "paired.png"))
    if outcome.blocks.height:
        blocks = figures.block_means(outcome.blocks,
                                     [c.name for c in outcome.spec.configurations])
        written.append(figures.save_figure(blocks, folder / "table1-blocks.png"))
    return [str(path.relative_to(out)) for path in written]


def run(args: argparse.Namespace) -> int:
    from analysis.cluster import check_address, check_reachable
    from analysis.study import check_recordings, study_recordings
    from analysis.study_spec import load_spec
    from dflog.world.output_files import output_lock

    base = load_build_options(args.config) if args.config else None
    spec = load_spec(args.spec, base)  # every key checked before anything is built or simulated
    if args.workers < 1:
        raise DflogError(f"--workers {args.workers}: expected at least 1")
    if args.cluster is not None:
        check_address(args.cluster)
    # Every input is checked before the output folder is touched, so a refused study leaves
    # the folder (and an earlier study's results in it) exactly as it was.
    files, problems = study_recordings(spec)
    check_recordings(spec, files)
    if args.cluster is not None:
        check_reachable(args.cluster)
    make_output_folder(args.out)
    with output_lock(args.out):
        return _run(args, spec, files, problems)


def _run(args: argparse.Namespace, spec: StudySpec, files: list[str],
         problems: list[tuple[str, str]]) -> int:
    from analysis.study import run_study, write_tables
    from analysis.study_report import study_markdown
    from dflog.world.output_files import results_into

    for _, message in problems:
        print(f"dflog study: {message}", file=sys.stderr)
    started = time.perf_counter()
    rooms = simulate_rooms(spec, args.out, args.workers)
    recordings = list(dict.fromkeys(rooms + files))
    outcome = run_study(spec, recordings, workers=args.workers, cluster=args.cluster,
                        progress=not args.no_progress, step=interrupts.raise_noted,
                        figure_recordings=[] if args.no_figures
                        else figure_recordings(spec, rooms, files))
    for recording, message in outcome.failures:
        print(f"dflog study: {recording}: {message}", file=sys.stderr)
    if not outcome.recordings:
        raise DflogError("no recording of the study could be scored (each is named above); "
                         "the earlier results, if any, are left as they were")
    command = f"uv run dflog study {shlex.quote(str(args.spec))} --out {shlex.quote(str(args.out))}"

    # the results appear together, and only once every one is written
    with results_into(args.out) as folder:
        write_tables(outcome, folder)
        figures = [] if args.no_figures else write_figures(outcome, folder)
        (folder / "study.md").write_text(study_markdown(outcome, command, figures),
                                         encoding="utf-8")
    print(f"{len(spec.configurations)} configuration(s) x {len(outcome.recordings)} "
          f"recording(s), {outcome.results.height} result rows in "
          f"{time.perf_counter() - started:.1f} s -> {args.out / 'study.md'}", file=sys.stderr)
    return 1 if outcome.failures or problems else 0
