"""Turn a cut or crashed recording into a valid indexed file.

Copies every complete, CRC-valid record of BROKEN (chunks of messages, metadata, attachments)
into OUT, a new file with fresh indexes, and prints what was kept and what was lost. A chunk
cut by the end of the file is kept only as far as it can be decompressed.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("broken", type=Path, metavar="BROKEN",
                        help="the cut or crashed .mcap recording")
    parser.add_argument("out", type=Path, metavar="OUT",
                        help="where to write the recovered recording")
    parser.add_argument("--force", action="store_true", help="replace OUT if it exists")


def run(args: argparse.Namespace) -> int:
    from dflog.recording.recover import recover

    report = recover(args.broken, args.out, force=args.force)
    for line in report.lines():
        print(line)
    print(f"wrote {args.out}")
    return 0
