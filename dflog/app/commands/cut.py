"""Cut a recording to a window of time and a set of topics.

Writes OUT with the messages of REC logged from --start (included) to --end (excluded) on the
topics kept, each message byte for byte as it was recorded (channel, sequence, log and publish
time, data). Chunks that lie wholly inside the selection are copied as they are, compressed;
the others are rebuilt from their kept messages. The rig, session, blueprint and every other
metadata record and attachment come along, with a dflog.cut record naming the source and the
selection. OUT is written beside its name and appears only when complete.

times (--start, --end), to the nanosecond:
  12.5                        seconds from the recording's first message (dflog info REC
                              shows its start and duration)
  @1704186012.5               Unix seconds
  2024-01-02T09:00:12.5Z      ISO-8601 with its zone (Z, +01:00)
Either bound may be left out. A window outside the recording, or one whose start is not
before its end, is refused with the recording's span in every form.

topics (--topics, --exclude): exact names or shell globs (fnmatch, case sensitive), several
after one option or the option repeated; --topics keeps only what it names, --exclude drops
from that. A pattern that matches no topic of REC is refused with the topics REC has.

latched topics: /tf_static (and any channel offered transient_local) holds state, so its
messages from before the window are carried to the window's start (log time = --start;
sequence, publish time and data kept) and the cut still places every sensor.

examples:
  dflog cut env1.mcap --start 10 --end 60 --out part.mcap
  dflog cut env1.mcap --exclude /pose/truth --out no-truth.mcap
  dflog cut env1.mcap --topics /scan /pose '/tf*' --end 30 --out laser.mcap
  dflog cut env1.mcap --start 2024-01-02T09:00:30Z --end @1704186090 --out minute.mcap
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dflog.app.commands.selection import add_selection_options, selection_from_args
from dflog.app.progress import progress_bar
from dflog.errors import DflogError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, metavar="REC",
                        help="the recording to cut (.mcap)")
    parser.add_argument("--out", type=Path, required=True, metavar="OUT",
                        help="the cut recording to write (.mcap)")
    parser.add_argument("--force", action="store_true", help="replace OUT if it exists")
    add_selection_options(parser, "recording")


def run(args: argparse.Namespace) -> int:
    from dflog.recording.cut import cut_recording

    topics, window = selection_from_args(args)
    try:
        with progress_bar("cutting", "chunks", remaining=False) as progress:
            report = cut_recording(args.recording, args.out, topics, window, force=args.force,
                                   progress=progress)
    except OSError as error:  # a full disk, a quota
        raise DflogError(f"{args.out}: cannot write the cut ({error.strerror}); the output is "
                         "as it was") from None
    for line in report.lines():
        print(line)
    print(f"wrote {args.out}")
    return 0


