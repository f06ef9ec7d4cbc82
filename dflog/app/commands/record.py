"""Record a field session from the rig's real sensors: laser, sonar ring, pose, all at once.

Every device runs in its own thread on one host clock; the live status shows each channel's
rate, errors, resyncs, reconnects, the file size and the elapsed time. Ctrl-C or SIGTERM stops
cleanly, as do --duration, the last of --stations and a full disk: the file is always a valid
recording. An unplugged device leaves a gap and an event, not a crash. A rig whose ports are
"emulator:<device>" (recorders/rigs/emulated.toml) is recorded from device emulators that are
started for the session.

A live view shows the maps growing while the session is recorded: --serve (the web viewer on
127.0.0.1 unless --bind says otherwise: open the printed address), --view (the native viewer)
or --connect URL (a Rerun viewer already running, e.g. on the operator's laptop). The view is a
second process that follows the file the recorder writes (`dflog view REC --follow`), so a
slow, closed or crashed viewer never costs the recording a message; a viewer that cannot be
reached is one warning line, and the session is recorded all the same. With --serve the viewer
stays up after the session until Ctrl-C.

examples:
  dflog record --rig my-robot.toml --out lab.mcap
  dflog record --rig my-robot.toml --out lab.mcap --serve
  dflog record --rig my-robot.toml --out lab.mcap --stations recordings/env1/blueprint.toml
  dflog record --rig recorders/rigs/emulated.toml --out emulated.mcap --duration 5
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

from analysis.view.serve import (
    DEFAULT_BIND,
    DEFAULT_GRPC_PORT,
    DEFAULT_WEB_PORT,
    check_port_free,
    no_display,
    unreachable,
)
from dflog.app.relaunch import dflog_command

STOP_TIMEOUT_S = 15.0     # a view given SIGTERM ends within this, or is killed
FINISH_TIMEOUT_S = 120.0  # a view catching up with the end of a session gets this long


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", required=True, type=Path, metavar="RIG.toml",
                        help="the rig: sensors, mounts and their ports (a file, or a built-in "
                             "rig's name: dflog rigs)")
    parser.add_argument("--out", required=True, type=Path, metavar="REC",
                        help="the recording to write (.mcap)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S seconds (default: until Ctrl-C)")
    parser.add_argument("--stations", type=Path, metavar="FILE",
                        help="stop and go: prompt for each [[station]] of FILE (a blueprint "
                             "will do) and take /pose from the operator")
    parser.add_argument("--force", action="store_true", help="replace REC if it exists")
    live = parser.add_mutually_exclusive_group()
    live.add_argument("--serve", action="store_true",
                      help="a live view of the maps in the web viewer (prints its address)")
    live.add_argument("--view", action="store_true", help="a live view in the native viewer")
    live.add_argument("--connect", metavar="URL",
                      help="a live view streamed to a Rerun viewer at URL, e.g. "
                           "rerun+http://laptop:9876/proxy")
    parser.add_argument("--bind", default=DEFAULT_BIND, metavar="ADDR",
                        help=f"--serve: the address to listen on (default {DEFAULT_BIND})")
    parser.add_argument("--port", type=int, default=DEFAULT_WEB_PORT, metavar="P",
                        help=f"--serve: the web page's port (default {DEFAULT_WEB_PORT})")
    parser.add_argument("--grpc-port", type=int, default=DEFAULT_GRPC_PORT, metavar="G",
                        help=f"--serve: the data's port (default {DEFAULT_GRPC_PORT})")


def run(args: argparse.Namespace) -> int:
    from recorders.session import record

    view = LiveViewProcess.start(args)
    try:
        summary = record(args.rig, args.out, duration=args.duration, stations=args.stations,
                         force=args.force)
    except BaseException:
        if view is not None:
            view.stop()
        raise
    print("\n".join(summary.lines()))
    if view is not None:
        if summary.signal is not None:
            view.stop()
        else:
            view.finish(serving=args.serve)
    if summary.signal is not None:  # the file is finished; the exit status still says why
        return 128 + summary.signal
    return 0


class LiveViewProcess:
    """``dflog view OUT --follow`` beside the recorder, in a process group of its own so that
    the recorder decides when it stops (it gets the session's Ctrl-C and SIGTERM)."""

    def __init__(self, process: subprocess.Popen[bytes]) -> None:
        self.process = process

    @classmethod
    def start(cls, args: argparse.Namespace) -> LiveViewProcess | None:
        """The live view the options ask for; None without one, or (one warning line) when
        its viewer cannot be reached: the session is recorded without it."""
        if args.connect:
            sink = ["--connect", args.connect]
            why = unreachable(args.connect)
            if why is not None:
                print(f"warning: no live view: {why}; recording without it",
                      file=sys.stderr, flush=True)
                return None
        elif args.serve:
            check_port_free(args.bind, args.port, "web viewer")
            check_port_free(args.bind, args.grpc_port, "gRPC")
            sink = ["--serve", "--bind", args.bind, "--port", str(args.port),
                    "--grpc-port", str(args.grpc_port)]
        elif args.view:
            if no_display():
                print("warning: no live view: no display for the native viewer (DISPLAY and "
                      "WAYLAND_DISPLAY are unset; --serve shows it in a browser); recording "
                      "without it", file=sys.stderr, flush=True)
                return None
            sink = ["--spawn"]
        else:
            return None
        command = dflog_command("view", str(args.out), "--follow", "--new-session", *sink)
        return cls(subprocess.Popen(command, stdin=subprocess.DEVNULL,
                                    start_new_session=True))

    def stop(self) -> None:
        """End the view now (SIGTERM: it stops its viewer too), and wait for it."""
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGTERM)
        try:
            self.process.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()

    def finish(self, serving: bool) -> None:
        """The session is over: let the view show its end; a served view stays up until
        Ctrl-C or SIGTERM."""
        if serving:
            print("the live view stays up until Ctrl-C", file=sys.stderr, flush=True)
        try:
            status = self.process.wait(timeout=None if serving else FINISH_TIMEOUT_S)
        except (KeyboardInterrupt, subprocess.TimeoutExpired):
            self.stop()
            return
        if status not in (0, 128 + signal.SIGINT, 128 + signal.SIGTERM):
            print(f"warning: the live view ended with status {status}; the recording is "
                  "complete", file=sys.stderr, flush=True)
