"""MATCH of the fused grid against the blueprint, for every fusion rule, on the shipped seed-1
recordings (one seed, one metric).

    uv run python scripts/fusion_study.py [--recordings recordings]

The default rule (analysis.fusion.DEFAULT_FUSION) is chosen by the paired five-seed study
instead: ``uv run dflog study recordings/paper-study.toml --out study/`` (docs/study.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from analysis.build import BuildConfig, build_maps
from analysis.fusion import FUSION_RULES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recordings", type=Path, default=Path("recordings"))
    args = parser.parse_args()
    paths = sorted(args.recordings.glob("env*/env*.mcap"))
    scores: dict[str, list[float]] = {rule: [] for rule in FUSION_RULES}
    print(f"| recording | {' | '.join(FUSION_RULES)} |")
    print(f"|---|{'---:|' * len(FUSION_RULES)}")
    for path in paths:
        row = []
        for rule in FUSION_RULES:
            result = build_maps(path, BuildConfig(fusion=rule, snapshot="end"))
            scores[rule].append(result.match["fused"])
            row.append(f"{result.match['fused']:+.3f}")
        print(f"| {path.stem} | {' | '.join(row)} |", flush=True)
    means = [f"**{sum(v) / len(v):+.4f}**" for v in scores.values()]
    print(f"| mean | {' | '.join(means)} |")


if __name__ == "__main__":
    main()
