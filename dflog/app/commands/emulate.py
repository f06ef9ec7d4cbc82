"""Run the rig's device emulators on pseudo-terminals, on their own, until Ctrl-C.

Prints the device path of each emulated port ("emulator:<device>" in the rig): point a driver,
a terminal program or `dflog record` with a rig naming these paths at them. Faults and start
modes come from the rig's [emulation] table (see recorders/rigs/emulated.toml).

examples:
  dflog emulate recorders/rigs/emulated.toml
  dflog emulate recorders/rigs/emulated.toml --dir /tmp/devices --rate-scale 10 --duration 60
  dflog emulate recorders/rigs/emulated.toml --fault flip_every=50 --fault unplug_every_s=20

faults (each a number, 0 = never; they apply to every emulated device):
  flip_every=N          one flipped bit in every N-th streamed frame
  garbage_every=N       random bytes before every N-th frame
  cut_every=N           every N-th frame cut mid-line
  unplug_every_s=S      the port disappears every S seconds...
  unplug_for_s=S        ...for S seconds (default 1)
  clock_jump_every_s=S  the device clock steps every S seconds...
  clock_jump_ms=MS      ...by MS milliseconds (default 2000)
"""

from __future__ import annotations

import argparse
import math
import signal
import threading
from pathlib import Path

from dflog.errors import DflogError
from dflog.world.rig import load_rig


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rig", type=Path, metavar="RIG.toml")
    parser.add_argument("--dir", type=Path, metavar="DIR",
                        help="where to put the device links (default: a new temporary folder)")
    parser.add_argument("--rate-scale", type=float, metavar="X",
                        help="run every device X times faster than real")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument("--fault", action="append", default=[], metavar="KEY=VALUE",
                        help="inject a fault (repeatable; see below), over the rig's "
                             "[emulation.faults]")


def _faults(items: list[str]) -> dict[str, float]:
    faults = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            faults[key.strip()] = float(value)
        except ValueError:
            raise DflogError(f"--fault {item!r}: expected KEY=NUMBER, e.g. flip_every=50") \
                from None
    return faults


def run(args: argparse.Namespace) -> int:
    for option, value in (("--rate-scale", args.rate_scale), ("--duration", args.duration)):
        if value is not None and not 0 < value < math.inf:
            raise DflogError(f"{option} {value}: expected a positive number")
    from recorders.emulators.options import emulation_options

    rig = load_rig(args.rig)
    faults = _faults(args.fault)
    emulation_options(rig, str(args.rig))  # refused before the simulator loads
    from recorders.emulators.runner import EmulatorSet

    emulators = EmulatorSet(rig, args.dir, args.rate_scale, faults)
    stop = threading.Event()
    stopped_by: list[int] = []

    def on_signal(number: int, frame: object) -> None:
        stopped_by.append(number)
        stop.set()

    previous = {number: signal.signal(number, on_signal)
                for number in (signal.SIGINT, signal.SIGTERM)}
    try:
        for port, path in emulators.start().items():
            print(f"{port:<24} {path}", flush=True)
        print("running; Ctrl-C stops", flush=True)
        stop.wait(args.duration)
        for name, stats in emulators.pause().items():
            counts = ", ".join(f"{key} {value}" for key, value in sorted(stats.items()))
            print(f"{name}: {counts or 'nothing sent'}")
    finally:
        emulators.stop()
        for number, handler in previous.items():
            signal.signal(number, handler)
    return 128 + stopped_by[0] if stopped_by else 0
