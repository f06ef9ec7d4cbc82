"""Run the rig's device emulators on pseudo-terminals, on their own, until Ctrl-C.

Prints the device path of each emulated port ("emulator:<device>" in the rig): point a driver,
a terminal program or `dflog record` with a rig naming these paths at them. Faults and start
modes come from the rig's [emulation] table (see recorders/rigs/emulated.toml).

examples:
  dflog emulate recorders/rigs/emulated.toml
  dflog emulate recorders/rigs/emulated.toml --dir /tmp/devices --rate-scale 10 --duration 60
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import threading
from pathlib import Path

from dflog.rig import load_rig
from recorders.emulators.runner import EmulatorSet


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rig", type=Path, metavar="RIG.toml")
    parser.add_argument("--dir", type=Path, metavar="DIR",
                        help="where to put the device links (default: a new temporary folder)")
    parser.add_argument("--rate-scale", type=float, metavar="X",
                        help="run every device X times faster than real")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")


def run(args: argparse.Namespace) -> int:
    emulators = EmulatorSet(load_rig(args.rig), args.dir, args.rate_scale)
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        for port, path in emulators.start().items():
            print(f"{port:<24} {path}", flush=True)
        print("running; Ctrl-C stops", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            stop.wait(args.duration)
        for name, stats in emulators.pause().items():
            counts = ", ".join(f"{key} {value}" for key, value in sorted(stats.items()))
            print(f"{name}: {counts or 'nothing sent'}")
    finally:
        emulators.stop()
        signal.signal(signal.SIGTERM, previous)
    return 0
