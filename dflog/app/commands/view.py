"""Scrub through the mapping in Rerun: raw readings, the sonar and laser LGMs, the conventional,
DF and fused maps side by side with the blueprint, as the maps grow.

Writes an .rrd (default: the recording's name with .rrd) that 'rerun FILE.rrd' opens, or streams
into the native viewer (--spawn), or serves the web viewer (--serve) on 127.0.0.1 unless --bind
says otherwise. Timelines: 'time' (when each reading was measured) and 'step' (the station of a
stop-and-go recording, else the number of range readings so far).

examples:
  dflog view env1.mcap                      # writes env1.rrd
  dflog view env1.mcap --spawn
  dflog view env1.mcap --serve --port 9090  # then open the printed address
"""

from __future__ import annotations

import argparse
import signal
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from analysis.build.config import BuildConfig
from analysis.view import DEFAULT_PERIOD_S
from analysis.view.serve import (
    DEFAULT_BIND,
    DEFAULT_GRPC_PORT,
    DEFAULT_WEB_PORT,
    check_port_free,
    start_web_viewer,
)
from dflog.app import interrupts
from dflog.app.commands.options import add_map_options, build_options, snapshot_argument

if TYPE_CHECKING:
    from analysis.view.render import ViewReport


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="REC", help="the recording (.mcap)")
    sink = parser.add_mutually_exclusive_group()
    sink.add_argument("--out", type=Path, metavar="FILE.rrd",
                      help="the .rrd to write (default: REC with the suffix .rrd)")
    sink.add_argument("--spawn", action="store_true", help="stream into the native viewer")
    sink.add_argument("--serve", action="store_true", help="serve the web viewer")
    parser.add_argument("--force", action="store_true", help="replace the .rrd if it exists")
    parser.add_argument("--port", type=int, default=DEFAULT_WEB_PORT, metavar="P",
                        help=f"--serve: the web page's port (default {DEFAULT_WEB_PORT})")
    parser.add_argument("--grpc-port", type=int, default=DEFAULT_GRPC_PORT, metavar="G",
                        help=f"--serve: the data's port (default {DEFAULT_GRPC_PORT})")
    parser.add_argument("--bind", default=DEFAULT_BIND, metavar="ADDR",
                        help=f"--serve: the address to listen on (default {DEFAULT_BIND})")
    add_map_options(parser)
    parser.add_argument("--snapshot", type=snapshot_argument, default=None,
                        metavar="station|end|SECONDS|reading",
                        help="when the maps are drawn: at the end of each station (the default "
                             f"for stop-and-go), every SECONDS (default {DEFAULT_PERIOD_S:g} for "
                             "a continuous drive), only at the end, or after every reading")


def run(args: argparse.Namespace) -> int:
    from analysis.view.render import default_snapshot, spawn_view, write_view
    from dflog.recording.reader import open_recording

    rec = open_recording(args.recording)
    options = build_options(args)
    config = BuildConfig(**{"snapshot": default_snapshot(rec), **options})
    with ExitStack() as stack:
        if args.serve:
            # Refuse busy ports before the build, not after it.
            check_port_free(args.bind, args.port, "web viewer")
            check_port_free(args.bind, args.grpc_port, "gRPC")
            folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="dflog-view-")))
            out = folder / Path(args.recording).with_suffix(".rrd").name
        else:
            out = args.out or Path(args.recording).with_suffix(".rrd")
        started = time.perf_counter()
        with _progress_bar() as progress:
            report = (spawn_view(rec, config, progress) if args.spawn
                      else write_view(rec, out, config, progress, force=args.force))
        _print_report(report, time.perf_counter() - started)
        if args.serve:
            return _serve(out, args)
    return 0


@contextmanager
def _progress_bar() -> Iterator[Callable[[int, int], None]]:
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    console = Console(stderr=True)
    with Progress(TextColumn("building the view"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("readings"), TimeRemainingColumn(), console=console,
                  transient=True) as bar:
        task = bar.add_task("view", total=None)

        def step(done: int, total: int) -> None:
            interrupts.raise_noted()  # a Ctrl-C dropped on the way stops the view here
            bar.update(task, completed=done, total=total)

        yield step


def _serve(rrd: Path, args: argparse.Namespace) -> int:
    viewer = start_web_viewer(rrd, args.bind, args.port, args.grpc_port)
    # The viewer runs in a session of its own: a SIGTERM to this process must stop it too.
    previous = signal.signal(signal.SIGTERM, _interrupt)
    print(f"serving the web viewer at {viewer.url}  (Ctrl-C stops it)\n"
          "  without a GPU the browser draws with software rendering: the viewer can take a "
          "minute\n  to show the recording (Rerun's welcome page until then)", flush=True)
    try:
        return viewer.wait()
    except KeyboardInterrupt:
        return 0
    finally:
        viewer.stop()
        signal.signal(signal.SIGTERM, previous)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _print_report(report: ViewReport, elapsed_s: float) -> None:
    frame = report.frame
    where = f" -> {report.out}" if report.out is not None else " -> the viewer"
    print(f"{report.source}: {frame.width} x {frame.height} cells at {frame.resolution:g} m, "
          f"{report.snapshots} snapshots of {', '.join(report.grids)}; {report.scans} scans, "
          f"{report.sonar_readings} sonar readings, {report.poses} poses, "
          f"{report.events} events, {elapsed_s:.1f} s{where}")
    for note in report.notes:
        print(f"  note: {note}")
