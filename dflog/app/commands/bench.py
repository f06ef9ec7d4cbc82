"""Speed and memory benchmarks, each measured side by side with its named baseline in one run.

Prints a table of every measurement and its ratio against the baseline; ``--json`` prints one
JSON object instead (the keys are a stable contract: names and meaning never change).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time

# Each module exposes ``run(quick: bool) -> dict[str, float]``: raw figures and their ratios.
SUITES: dict[str, str] = {
    "cli": "dflog.app.bench.cli",
    "api": "dflog.app.bench.api",
    "format": "dflog.app.bench.format",
    "analysis": "dflog.app.bench.lgm",
    "build": "dflog.app.bench.build",
    "view": "dflog.app.bench.view",
    "metrics": "dflog.app.bench.metrics",
    "score": "dflog.app.bench.score",
    "study": "dflog.app.bench.study",
    "record": "dflog.app.bench.record",
    "live": "dflog.app.bench.live",
    "import": "dflog.app.bench.importer",
    "carmen": "dflog.app.bench.carmen",
}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true",
                        help="smaller workloads (a smoke test; ratios are less stable)")
    parser.add_argument("--only", action="append", choices=sorted(SUITES), metavar="SUITE",
                        help=f"run only this suite (repeatable): {', '.join(SUITES)}")


def run(args: argparse.Namespace) -> int:
    results: dict[str, float] = {}
    for suite in args.only or list(SUITES):
        started = time.perf_counter()
        if not args.json:
            print(f"[{suite}] running...", file=sys.stderr, flush=True)
        module = importlib.import_module(SUITES[suite])
        figures = module.run(quick=args.quick)
        results.update(figures)
        if not args.json:
            elapsed = time.perf_counter() - started
            print(f"[{suite}] done in {elapsed:.1f} s", file=sys.stderr, flush=True)
            width = max(len(key) for key in figures)
            for key, value in figures.items():
                print(f"  {key:<{width}}  {value:,.4g}")
    if args.json:
        print(json.dumps(results, sort_keys=True))
    return 0
