"""Soak test of the session recorder: the emulated rig at ten times the real rates for ten minutes.

Records through the real drivers (emulators in their own process), samples the recorder's
resident memory every few seconds, and reports memory over time, what the emulators sent
against what the recording holds, and the recorder's CPU fraction.

    uv run python scripts/soak.py                   # 10 minutes at 10x
    uv run python scripts/soak.py --minutes 1 --every 5
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

from dflog.app.bench.record import dropped, session


def resident_mb() -> float:
    """This process's resident set size (Linux /proc), in MB."""
    with open("/proc/self/statm") as statm:
        pages = int(statm.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--rate-scale", type=float, default=10.0)
    parser.add_argument("--every", type=float, default=30.0, metavar="S",
                        help="seconds between memory samples (default: 30)")
    parser.add_argument("--keep", type=Path, metavar="DIR",
                        help="keep the recording in DIR (default: a temporary folder)")
    args = parser.parse_args(argv)

    samples: list[tuple[float, float]] = []
    done = threading.Event()
    started = time.monotonic()

    def sample() -> None:
        while not done.wait(args.every):
            samples.append((time.monotonic() - started, resident_mb()))
            print(f"  {samples[-1][0]:7.0f} s  {samples[-1][1]:8.1f} MB", flush=True)

    directory = args.keep or Path(tempfile.mkdtemp(prefix="dflog-soak-"))
    directory.mkdir(parents=True, exist_ok=True)
    print(f"soak: {args.minutes:g} min at {args.rate_scale:g}x, recording in {directory}")
    print("  elapsed   resident")
    samples.append((0.0, resident_mb()))
    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    summary = session(args.rate_scale, args.minutes * 60.0, directory)
    done.set()
    sampler.join()
    samples.append((time.monotonic() - started, resident_mb()))

    emitted, lacking, overruns = dropped(summary)
    first, last = samples[1] if len(samples) > 2 else samples[0], samples[-1]
    growth = (last[1] - first[1]) / max((last[0] - first[0]) / 60.0, 1e-9)
    print(f"recorded {summary.duration_s:.0f} s, {summary.size_bytes / 1e6:.1f} MB: "
          f"{summary.stop_reason}")
    print(f"emulators sent {emitted} messages intact, the recording lacks {lacking}; "
          f"{overruns} frames overran the recorder's input buffer")
    print(f"recorder CPU {summary.cpu_s / summary.duration_s:.1%} of one core")
    print(f"resident memory {samples[0][1]:.1f} MB at start, {last[1]:.1f} MB at the end, "
          f"{growth:+.2f} MB/min after the first sample")
    print(f"events: {dict(summary.events) or 'none'}")
    return 0 if lacking + overruns == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
