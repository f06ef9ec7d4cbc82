"""Scrub through the mapping in Rerun: raw readings, the sonar and laser LGMs, the conventional,
DF and fused maps side by side with the blueprint, as the maps grow.

Writes an .rrd (default: the recording's name with .rrd) that 'rerun FILE.rrd' opens, or streams
into the native viewer (--spawn), or serves the web viewer (--serve) on 127.0.0.1 unless --bind
says otherwise. Timelines: 'time' (when each reading was measured) and 'step' (the station of a
stop-and-go recording, else the number of range readings so far).

With --follow the view follows a recording that is still being written (a `dflog record`
session, from a second shell or another machine's shared folder): every chunk the recorder
closes (at least one a second) is read, mapped and shown, with each channel's rate and the
sensors that fall silent. It ends when the session does (or, if the recorder dies, at the last
complete chunk, saying so). --follow serves the web viewer unless --out, --spawn or --connect
says otherwise; the maps then equal `dflog build` of the finished recording.

examples:
  dflog view env1.mcap                      # writes env1.rrd
  dflog view env1.mcap --spawn
  dflog view env1.mcap --serve --port 9090  # then open the printed address
  dflog view session.mcap --follow          # a session being recorded, in the browser
  dflog view session.mcap --follow --connect rerun+http://laptop:9876/proxy
"""

from __future__ import annotations

import argparse
import signal
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

from analysis.rebuild.config import BuildConfig
from analysis.view import DEFAULT_PERIOD_S
from analysis.view.serve import (
    DEFAULT_BIND,
    DEFAULT_GRPC_PORT,
    DEFAULT_WEB_PORT,
    check_port_free,
    start_web_viewer,
)
from dflog.app.commands.options import add_map_options, build_options, snapshot_argument
from dflog.app.progress import progress_bar
from dflog.errors import DflogError

if TYPE_CHECKING:
    from analysis.view.live import LiveReport
    from analysis.view.render import ViewReport


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="REC", help="the recording (.mcap)")
    sink = parser.add_mutually_exclusive_group()
    sink.add_argument("--out", type=Path, metavar="FILE.rrd",
                      help="the .rrd to write (default: REC with the suffix .rrd)")
    sink.add_argument("--spawn", action="store_true", help="stream into the native viewer")
    sink.add_argument("--serve", action="store_true", help="serve the web viewer")
    sink.add_argument("--connect", metavar="URL",
                      help="stream into a Rerun viewer already running at URL, e.g. "
                           "rerun+http://127.0.0.1:9876/proxy")
    parser.add_argument("--follow", action="store_true",
                        help="follow REC while another process writes it, updating the view as "
                             "each chunk closes (default sink: --serve)")
    # a recorder's own live view: follow only the session it is starting (not an older file)
    parser.add_argument("--new-session", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--update-period", type=float, default=None, metavar="S",
                        help="--follow: derive and show the maps every S seconds of wall time "
                             "(default 0.25: each chunk the recorder closes, about one a second)")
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
    if args.follow:
        return _follow(args)
    if args.connect or args.update_period is not None:
        option = "--connect" if args.connect else "--update-period"
        raise DflogError(f"{option} streams a view as the recording grows: expected --follow "
                         "with it")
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
        with progress_bar("building the view", "readings") as progress:
            report = (spawn_view(rec, config, progress) if args.spawn
                      else write_view(rec, out, config, progress, force=args.force))
        _print_report(report, time.perf_counter() - started)
        if args.serve:
            return _serve(out, args)
    return 0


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


def _follow(args: argparse.Namespace) -> int:
    """The live view: follow REC into the chosen sink (the web viewer by default)."""
    import sys

    from analysis.view.live import DEFAULT_UPDATE_PERIOD_S, follow
    from analysis.view.render import connect_view, rrd_output, spawn_viewer

    if args.snapshot is not None:
        raise DflogError("--snapshot: a followed view draws the maps every --update-period "
                         "seconds instead")
    period = DEFAULT_UPDATE_PERIOD_S if args.update_period is None else args.update_period
    if not 0 <= period < float("inf"):
        raise DflogError(f"--update-period {period}: expected a non-negative number of seconds")
    config = BuildConfig(**build_options(args))
    path = Path(args.recording)

    def waiting(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    started, started_ns = time.perf_counter(), time.time_ns()
    with ExitStack() as stack:
        viewer = None
        if args.out is not None:
            out = stack.enter_context(rrd_output(args.out, path, args.force))
            connect = lambda stream: stream.save(out)  # noqa: E731
        elif args.spawn:
            connect = spawn_viewer
        elif args.connect:
            connect = connect_view(args.connect)
        else:
            viewer = start_web_viewer(None, args.bind, args.port, args.grpc_port)
            stack.callback(viewer.stop)
            print(f"serving the live view at {viewer.url}  (Ctrl-C stops it)", flush=True)
            connect = connect_view(viewer.proxy)
        report = follow(path, connect, config, period, waiting,
                        since_ns=started_ns if args.new_session else None)
        _print_live_report(report, time.perf_counter() - started, args.out)
        if viewer is not None:
            print(f"the session has ended; still serving {viewer.url} (Ctrl-C stops it)",
                  flush=True)
            previous = signal.signal(signal.SIGTERM, _interrupt)
            try:
                viewer.wait()
            except KeyboardInterrupt:
                pass
            finally:
                signal.signal(signal.SIGTERM, previous)
    return 0


def _print_live_report(report: LiveReport, elapsed_s: float, out: Path | None) -> None:
    how = ("finished" if report.finished else "stopped before the end" if report.stopped
           else "left")
    frame = report.frame
    size = (f"{frame.width} x {frame.height} cells at {frame.resolution:g} m"
            if frame is not None else "no map")
    print(f"{report.source}: followed, {how}: {report.messages} messages, {report.mapped} "
          f"readings mapped, {report.updates} updates, {size}, {elapsed_s:.1f} s"
          + (f" -> {out}" if out is not None else ""))
    for note in report.notes:
        print(f"  note: {note}")
