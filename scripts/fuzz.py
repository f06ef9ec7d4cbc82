"""Soak fuzzing: the properties of tests/test_fuzz.py (damaged recordings through the reader,
info, recover and import ros2; random bytes through the CARMEN, SCIP 2.0 and line-protocol
parsers; random number rows, NaN and inf among them, through import table; any value at any
key of a study spec or a map_server YAML, the inputs of study and score; any --start, --end,
--topics and --exclude through dflog cut and dflog import table; any name through dflog rigs
--toml) with many more
examples, round after round with a fresh seed, until a round fails or the time is up. A failure
prints hypothesis' smallest failing example and the seed to rerun.

    uv run python scripts/fuzz.py                        # 30 minutes, 2000 examples a round
    uv run python scripts/fuzz.py --minutes 5 --examples 500 -k carmen
    DFLOG_FUZZ_SEED=1234 DFLOG_FUZZ_EXAMPLES=2000 uv run pytest tests/test_fuzz.py  # rerun
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=30.0, help="stop after this long")
    parser.add_argument("--examples", type=int, default=2000,
                        help="examples per property and round (default 2000)")
    parser.add_argument("-k", dest="select", help="only the properties matching (pytest -k)")
    args = parser.parse_args()
    deadline = time.monotonic() + args.minutes * 60
    rounds = 0
    while time.monotonic() < deadline:
        seed = random.randrange(2**32)
        env = {**os.environ, "DFLOG_FUZZ_EXAMPLES": str(args.examples),
               "DFLOG_FUZZ_SEED": str(seed)}
        command = [sys.executable, "-m", "pytest", "tests/test_fuzz.py", "-q", "-x", "-p",
                   "no:cacheprovider", *(["-k", args.select] if args.select else [])]
        print(f"round {rounds + 1}: seed {seed}, {args.examples} examples a property",
              flush=True)
        if subprocess.run(command, cwd=REPO, env=env, check=False).returncode != 0:
            print(f"FAILED with DFLOG_FUZZ_SEED={seed} DFLOG_FUZZ_EXAMPLES={args.examples}",
                  flush=True)
            return 1
        rounds += 1
    print(f"{rounds} rounds, no failure")
    return 0


if __name__ == "__main__":
    sys.exit(main())
