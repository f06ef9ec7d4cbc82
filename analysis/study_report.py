"""study.md: what a study compared and how it scored it, the headline table, the paired
verdicts, which verdicts hold across the scoring conventions, Table 1 over seeds and the rooms
one by one (``analysis.study`` computes every number; this module only lays them out)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import polars as pl

from analysis.options import ConventionalParams
from analysis.rebuild import BuildConfig
from analysis.study import StudyOutcome
from analysis.study_spec import FIXED_KEYS, Configuration


def study_markdown(outcome: StudyOutcome, command: str = "",
                   figures: Sequence[str] = ()) -> str:
    """What was compared, how it was scored, the headline table, the paired verdicts with rooms
    as the unit, which verdicts hold across the scoring conventions, Table 1 over seeds, the
    rooms one by one and the figures."""
    spec = outcome.spec
    environments = sorted(set(outcome.results["environment"].to_list()))
    lines = [f"# Study: {spec.name}", ""]
    if command:
        lines += [f"Written by `{command}`; rerun it to reproduce every number here.", ""]
    if spec.description:
        lines += [spec.description, ""]
    evaluation = spec.evaluation
    margins = ", ".join(f"{m} {v:g}" for m, v in evaluation.margins) or "none"
    lines += [f"{len(spec.configurations)} configurations x {len(outcome.recordings)} recordings "
              f"of {len(environments)} rooms; metrics: {', '.join(spec.metrics)} "
              "(docs/metrics.md). The unit of evidence is the room: each room's seeds are "
              "averaged first.", "",
              f"Scoring: boundary scores against the faces the rig could observe; exact-cell "
              f"and probabilistic metrics with walls {evaluation.walls}; `*_clamped` scores "
              f"after one clamp [{evaluation.clamp[0]:g}, {evaluation.clamp[1]:g}] for every "
              f"map; tie margins: {margins}; alpha {evaluation.alpha:g}.", ""]
    lines += ["| configuration | grid | keys | " + " | ".join(spec.metrics) + " |",
              "|---|---|---|" + "---:|" * len(spec.metrics)]
    stats = {(r["configuration"], r["metric"]): r for r in outcome.summary.iter_rows(named=True)}
    for configuration in spec.configurations:
        cells = []
        for metric in spec.metrics:
            row = stats.get((configuration.name, metric))
            cells.append("n/a" if row is None else
                         f"{row['mean']:.3f} ± {row['sd']:.3f}" if row["sd"] is not None
                         else f"{row['mean']:.3f}")
        lines.append(f"| {configuration.name} | {configuration.grid} | "
                     f"{_differing(configuration)} | " + " | ".join(cells) + " |")
    lines += ["", "Mean ± sd over recordings.", ""]
    lines += _pairs_section(outcome)
    lines += _conventions_section(outcome)
    lines += _table1_section(outcome)
    lines += _per_room(outcome)
    if outcome.failures:
        lines += ["## Failed recordings (left out of every table)", ""]
        lines += [f"- {recording}: {message}" for recording, message in outcome.failures]
        lines.append("")
    if figures:
        lines += ["## Figures", ""] + [f"![{Path(f).stem}]({f})" for f in figures] + [""]
    return "\n".join(lines)


def _pairs_section(outcome: StudyOutcome) -> list[str]:
    spec = outcome.spec
    if not outcome.pairs.height:
        return []
    lines = ["## Paired differences (a - b)", "",
             "Mean of the room means, its 95% room-clustered bootstrap interval, rooms won by "
             "a/b/tied within the margin, and the verdict. Primary pairs are tested as "
             "declared; the others are exploratory, their p-values Holm-adjusted over every "
             "exploratory pair and metric.", ""]
    for primary, title in ((True, "### Primary"), (False, "### Exploratory")):
        part = outcome.pairs.filter(pl.col("primary") == primary)
        if not part.height:
            continue
        lines += [title, "", "| a | b | " + " | ".join(spec.metrics) + " |",
                  "|---|---|" + "---|" * len(spec.metrics)]
        for (a, b), rows in part.group_by("a", "b", maintain_order=True):
            by_metric = {r["metric"]: r for r in rows.iter_rows(named=True)}
            cells = [_pair_cell(by_metric[metric]) for metric in spec.metrics]
            lines.append(f"| {a} | {b} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [f"Bootstrap: {spec.resamples} resamples of the rooms and, within each, of its "
              f"seeds (seed {spec.seed}). A verdict \"a better\" needs the interval to exclude "
              "0 and the (adjusted) t-test on room means p < alpha; \"equivalent\" the two "
              "one-sided tests at the margin; else \"inconclusive\" (analysis/stats.py). "
              "The naive interval over recordings is in pairs.csv, for comparison.", ""]
    return lines


def _pair_cell(row: dict[str, Any]) -> str:
    return (f"{row['mean']:+.4f} [{row['low']:+.4f}, {row['high']:+.4f}] "
            f"{row['room_a_wins']}/{row['room_b_wins']}/{row['room_ties']} "
            f"**{row['verdict']}**")


def _conventions_section(outcome: StudyOutcome) -> list[str]:
    table = outcome.conventions
    if not table.height:
        return []
    pairs = list(dict.fromkeys(zip(table["a"], table["b"], strict=True)))
    lines = ["## Do the verdicts depend on the scoring convention?", "",
             "Each declared pair scored under every convention of the sweep (boundary "
             "tolerance k, wall convention, clamp); the room-clustered mean difference and the "
             "verdict at the unadjusted p.", "",
             "| family | convention | " + " | ".join(f"{a} - {b}" for a, b in pairs) + " |",
             "|---|---|" + "---|" * len(pairs)]
    cells: dict[tuple[str, str], dict[tuple[str, str], dict[str, Any]]] = {}
    for row in table.iter_rows(named=True):
        cells.setdefault((row["family"], row["convention"]), {})[(row["a"], row["b"])] = row
    for (family, convention), by_pair in cells.items():
        lines.append(f"| {family} | {convention} | " + " | ".join(
            f"{by_pair[p]['mean']:+.4f} {by_pair[p]['verdict']}" for p in pairs) + " |")
    lines += ["", "Across the sweep:", ""]
    for a, b in pairs:
        for family in ("geometry", "calibration"):
            part = table.filter((pl.col("a") == a) & (pl.col("b") == b)
                                & (pl.col("family") == family))
            verdicts = dict.fromkeys(part["verdict"].to_list())
            if len(verdicts) == 1:
                lines.append(f"- {a} - {b}, {family}: **holds** ({next(iter(verdicts))} under "
                             f"all {part.height} conventions).")
            else:
                counts = ", ".join(f"{v} under {part.filter(pl.col('verdict') == v).height}"
                                   for v in verdicts)
                lines.append(f"- {a} - {b}, {family}: **flips** ({counts}).")
    return [*lines, ""]


def _table1_section(outcome: StudyOutcome) -> list[str]:
    """Table 1 over seeds: each block's mean per recording, then mean ± sd over the recordings
    of its room, for the first declared pair's two configurations."""
    spec = outcome.spec
    if not outcome.blocks.height or not spec.pairs:
        return []
    a, b = (spec.primary or spec.pairs)[0]
    grouped = outcome.blocks.filter(pl.col("configuration").is_in([a, b])).group_by(
        "environment", "sample", "truth", "added", "configuration", maintain_order=True).agg(
        pl.col("cells").first(), pl.col("mean").mean().alias("m"),
        pl.col("mean").std().alias("sd"), pl.col("mean").count().alias("n"))
    by_key = {(r["environment"], r["sample"], r["configuration"]): r
              for r in grouped.iter_rows(named=True)}
    lines = ["## Table 1 over seeds", "",
             f"Each sample block's mean probability, mean ± sd over its room's seeds, for {b} "
             f"(the paper's Stepan column) and {a} (its DF column). Blocks marked *added* are "
             "not in the paper.", "",
             f"| room | block | truth | cells | seeds | {b} | {a} |",
             "|---|---|---|---:|---:|---:|---:|"]
    for key in dict.fromkeys((r["environment"], r["sample"]) for r in grouped.iter_rows(
            named=True)):
        ra, rb = by_key.get((*key, a)), by_key.get((*key, b))
        if ra is None or rb is None:
            continue
        name = f"{key[1]} *added*" if ra["added"] else key[1]
        lines.append(f"| {key[0]} | {name} | {ra['truth']} | {ra['cells']} | {ra['n']} | "
                     f"{_mean_sd(rb)} | {_mean_sd(ra)} |")
    return [*lines, ""]


def _mean_sd(row: dict[str, Any]) -> str:
    return f"{row['m']:.3f} ± {row['sd']:.3f}" if row["sd"] is not None else f"{row['m']:.3f}"


def _per_room(outcome: StudyOutcome) -> list[str]:
    """Per room, the mean difference over its seeds of the first metric for each declared pair
    (the primary ones, else every pair): where a wins and where it loses."""
    spec = outcome.spec
    pairs = spec.primary or spec.pairs
    if not pairs or outcome.results.height == 0:
        return []
    metric = spec.metrics[0]
    part = outcome.results.filter(pl.col("metric") == metric)
    wide = part.pivot(on="configuration", index=["recording", "environment"], values="value")
    environments = list(dict.fromkeys(wide["environment"].to_list()))
    lines = [f"## Per room ({metric}, mean a - b over the room's seeds)", "",
             "| room | " + " | ".join(f"{a} - {b}" for a, b in pairs) + " |",
             "|---|" + "---:|" * len(pairs)]
    for environment in environments:
        rows = wide.filter(pl.col("environment") == environment)
        cells = [f"{(rows[a] - rows[b]).mean():+.3f}" if a in rows.columns and b in rows.columns
                 else "n/a" for a, b in pairs]
        lines.append(f"| {environment} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _differing(configuration: Configuration) -> str:
    """The keys in which a configuration differs from the BuildConfig defaults."""
    defaults = BuildConfig()
    keys = [f"{k}={_short(v)}" for k, v in configuration.options
            if k not in FIXED_KEYS and getattr(defaults, k) != v]
    return ", ".join(keys) or "defaults"


def _short(value: object) -> str:
    if isinstance(value, ConventionalParams):
        return f"({value.t_free:g}/{value.t_occ:g}, k={value.neighbourhood}, {value.output})"
    return str(value)
