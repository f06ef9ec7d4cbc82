"""The numbers the docs quote are the numbers the code and its generated results give.

Results come from files a command wrote, committed under docs/results/ (each says at its top
which command wrote it): ``paper-study.md`` is the ``study.md`` of ``dflog study
recordings/paper-study.toml``, ``real-data.md`` the output of ``scripts/real_data_study.py``.
A figure quoted in README.md or docs/*.md is checked against the file it comes from, at the
precision it is quoted to; a constant of the code quoted in a doc (a default, a size, a bound) is
checked against the code. Nothing is recomputed here: the test reads files and imports constants.

A claim is a phrase of a doc with ``{}`` where its numbers stand, and where each number comes
from. A sentence rewritten so that the phrase no longer reads as it did fails the test too:
update the phrase here with the doc.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

from analysis.options import LASER_TRUST, SONAR_TRUST

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "docs" / "results"
NUMBER = r"[+-]?(?:\d{1,3}(?:,\d{3})+|\d+)(?:\.\d+)?"


# --- numbers and their precision -----------------------------------------------------------------

@dataclass(frozen=True)
class Figure:
    """A number as printed: its value and how many decimals it was printed with."""

    value: float
    decimals: int

    @classmethod
    def parse(cls, text: str) -> Figure:
        text = text.replace(",", "")
        return cls(float(text), len(text.split(".")[1]) if "." in text else 0)

    def __neg__(self) -> Figure:
        return Figure(-self.value, self.decimals)


def exact(value: float) -> Figure:
    """A number of the code: known to full precision."""
    return Figure(float(value), 15)


def agrees(quoted: str, source: Figure) -> bool:
    """``quoted`` is ``source`` rounded to the decimals it is quoted with (allowing for the
    rounding of the source itself when that was printed too)."""
    q = Figure.parse(quoted)
    if source.decimals <= q.decimals:  # quoted as printed, or with zeros added
        return abs(q.value - source.value) <= 1e-9
    slack = 0.5 * 10.0 ** -q.decimals + 0.5 * 10.0 ** -source.decimals
    return abs(q.value - source.value) <= slack + 1e-12


def words(text: str) -> str:
    return re.sub(r"\s+", " ", text)


@cache
def doc(name: str) -> str:
    """A doc's text with its line breaks folded into spaces (prose is wrapped anywhere)."""
    return words((REPO / name).read_text(encoding="utf-8"))


@cache
def raw(name: str) -> str:
    return (REPO / name).read_text(encoding="utf-8")


def tables(text: str) -> list[list[list[str]]]:
    """Every Markdown table of a text: rows of stripped cells, the separator row dropped."""
    found, current = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(re.fullmatch(r":?-+:?", c) for c in cells):
                current.append(cells)
        elif current:
            found.append(current)
            current = []
    return found


def table(text: str, *header: str) -> list[list[str]]:
    """The table whose header row begins with these cells."""
    for candidate in tables(text):
        if candidate[0][:len(header)] == list(header):
            return candidate
    raise AssertionError(f"no table with header {header!r}")


# --- the generated results -----------------------------------------------------------------------

PAIR_CELL = re.compile(rf"(?P<mean>{NUMBER}) \[(?P<low>{NUMBER}), (?P<high>{NUMBER})\] "
                       r"(?P<a_wins>\d+)/(?P<b_wins>\d+)/(?P<ties>\d+) "
                       r"\*\*(?P<verdict>[a-z ]+)\*\*")


@dataclass
class Study:
    configurations: int
    recordings: int
    rooms: int
    summary: dict[tuple[str, str], tuple[Figure, Figure]]
    pairs: dict[tuple[str, str, str], dict[str, object]]
    conventions_rows: list[list[str]]
    conventions: dict[tuple[str, str, str], tuple[Figure, str]]
    sweep: dict[tuple[str, str, str], str]
    table1_rows: list[list[str]]

    def pair(self, a: str, b: str, metric: str) -> dict[str, object]:
        return self.pairs[(a, b, metric)]

    def block(self, room: str, block: str, column: str) -> Figure:
        header = self.table1_rows[0]
        for row in self.table1_rows[1:]:
            if row[0] == room and row[1].split()[0] == block:
                return Figure.parse(row[header.index(column)].split(" ± ")[0])
        raise KeyError((room, block))


@cache
def study() -> Study:
    """docs/results/paper-study.md, as `dflog study` wrote it."""
    text = raw("docs/results/paper-study.md")
    counts = re.search(r"(\d+) configurations x (\d+) recordings of (\d+) rooms", text)
    assert counts, "paper-study.md: no 'N configurations x N recordings of N rooms' line"
    headline = table(text, "configuration", "grid", "keys")
    summary = {}
    for row in headline[1:]:
        for metric, cell in zip(headline[0][3:], row[3:], strict=True):
            mean, sd = cell.split(" ± ")
            summary[(row[0], metric)] = (Figure.parse(mean), Figure.parse(sd))
    pairs: dict[tuple[str, str, str], dict[str, object]] = {}
    for part in tables(text):
        if part[0][:2] != ["a", "b"]:
            continue
        for row in part[1:]:
            for metric, cell in zip(part[0][2:], row[2:], strict=True):
                match = PAIR_CELL.fullmatch(cell)
                assert match, f"paper-study.md: unreadable pair cell {cell!r}"
                fields: dict[str, object] = {k: Figure.parse(match[k])
                                             for k in ("mean", "low", "high", "a_wins",
                                                       "b_wins", "ties")}
                fields["verdict"] = match["verdict"]
                pairs[(row[0], row[1], metric)] = fields
    conventions_rows = table(text, "family", "convention")
    conventions = {}
    for row in conventions_rows[1:]:
        for label, cell in zip(conventions_rows[0][2:], row[2:], strict=True):
            mean, verdict = cell.split(" ", 1)
            conventions[(row[0], row[1], label)] = (Figure.parse(mean), verdict)
    sweep = {(m[1], m[2], m[3]): m[4] for m in re.finditer(
        r"^- (\S+) - (\S+), (geometry|calibration): \*\*\w+\*\* \((.*)\)\.$", text, re.M)}
    return Study(int(counts[1]), int(counts[2]), int(counts[3]), summary, pairs,
                 conventions_rows, conventions, sweep, table(text, "room", "block"))


@cache
def real_data() -> dict[str, list[list[str]]]:
    """docs/results/real-data.md, as scripts/real_data_study.py printed it."""
    text = raw("docs/results/real-data.md")
    grids = {m[1]: (int(m[2]), int(m[3])) for m in re.finditer(r"^(\w+): grid (\d+) x (\d+)$",
                                                                text, re.M)}
    return {"iou": table(text, "options", "intel"),
            "drives": table(text, "options", "swept floor occupied env1 / env2 / env3 / env4"),
            "grids": grids}


def iou(variant: str, log: str, tolerance: int) -> Figure:
    """IoU against OctoMap of one variant on one log (``log`` "min": the worst of the six)."""
    rows = real_data()["iou"]
    row = next(r for r in rows[1:] if r[0] == variant)
    return Figure.parse(row[rows[0].index(log)].split(" / ")[tolerance])


def ious(variant: str, tolerance: int) -> list[Figure]:
    return [iou(variant, log, tolerance) for log in real_data()["iou"][0][1:-1]]


def drive(variant: str, column: int) -> list[Figure]:
    """A row of the continuous-drive table: column 1 the swept floor's occupied share per room
    (percent), 2 the corridor's, 3.. the means of F1 and MATCH."""
    row = next(r for r in real_data()["drives"][1:] if r[0] == variant)
    return [Figure.parse(v.rstrip("%")) for v in row[column].split(" / ")]


def lowest(figures: list[Figure]) -> Figure:
    return min(figures, key=lambda f: f.value)


def highest(figures: list[Figure]) -> Figure:
    return max(figures, key=lambda f: f.value)


# --- sources of a claim's numbers ----------------------------------------------------------------

Source = Callable[[], Figure]


def pair(a: str, b: str, metric: str, field: str = "mean", sign: int = 1) -> Source:
    def get() -> Figure:
        figure = study().pair(a, b, metric)[field]
        assert isinstance(figure, Figure)
        return -figure if sign < 0 else figure
    return get


def df(b: str, metric: str, field: str = "mean", sign: int = 1) -> Source:
    return pair("df-bayes-trust", b, metric, field, sign)


def mean(configuration: str, metric: str) -> Source:
    return lambda: study().summary[(configuration, metric)][0]


def convention(family: str, name: str, b: str) -> Source:
    return lambda: study().conventions[(family, name, f"df-bayes-trust - {b}")][0]


def sweep_count(b: str, family: str) -> Source:
    """N of a sweep line that holds: '... under all N conventions'."""
    def get() -> Figure:
        line = study().sweep[("df-bayes-trust", b, family)]
        found = re.fullmatch(r"\w[\w ]* under all (\d+) conventions", line)
        assert found, f"the sweep of df-bayes-trust - {b}, {family} does not hold: {line}"
        return Figure.parse(found[1])
    return get


def rooms() -> Figure:
    return Figure.parse(str(study().rooms))


def value(x: float) -> Source:
    return lambda: exact(x)


def printed(x: float, decimals: int) -> Source:
    return lambda: Figure(x, decimals)


Claim = tuple[str, str, tuple[Source, ...]]


def check(claims: list[Claim]) -> list[str]:
    """Each claim's phrase found in its doc, and each of its numbers agreeing with its source;
    the disagreements, one line each."""
    problems = []
    for name, phrase, sources in claims:
        pattern = re.escape(words(phrase)).replace(r"\{\}", f"({NUMBER})")
        found = re.search(pattern, doc(name))
        if found is None:
            problems.append(f"{name}: no longer reads {phrase!r} (update the claim with the doc)")
            continue
        assert len(found.groups()) == len(sources), f"{phrase!r}: one source per number"
        for quoted, source in zip(found.groups(), sources, strict=True):
            figure = source()
            if not agrees(quoted, figure):
                problems.append(f"{name}: {quoted} in {phrase!r}, the source says "
                                f"{figure.value:.{min(figure.decimals, 6)}f}")
    return problems


# --- the study's results -------------------------------------------------------------------------

DOC_VERDICTS = {"equivalent": "equivalent", "inconclusive": "inconclusive",
                "DF better": "a better", "better": "a better",
                "laser better": "b better", "worse": "b better"}
DOC_CELL = re.compile(rf"(?P<mean>{NUMBER})(?: \[(?P<low>{NUMBER}), (?P<high>{NUMBER})\])?"
                      r"(?: (?P<a_wins>\d+)/(?P<b_wins>\d+)/(?P<ties>\d+))? "
                      r"(?:\*\*)?(?P<verdict>[A-Za-z ]+?)(?:\*\*)?")
METRIC_COLUMNS = {"boundary F (k = 1)": "boundary_f_k1", "exact-cell F1": "f1",
                  "MATCH, clamped": "match_bits_clamped", "MATCH clamped": "match_bits_clamped",
                  "Brier, clamped": "brier_clamped", "Brier clamped": "brier_clamped"}


def pair_table_problems(name: str, header: str, rows: dict[str, tuple[str, str]]) -> list[str]:
    """A doc's table of paired verdicts (rows: the pair named by the row's first cell, columns:
    metrics) against the study's."""
    part = table(raw(name), header)
    problems = []
    seen = set()
    for row in part[1:]:
        key = next((k for k in rows if row[0].startswith(k)), None)
        if key is None:
            problems.append(f"{name}: a row of {header!r} names no known pair: {row[0]!r}")
            continue
        seen.add(key)
        a, b = rows[key]
        for column, cell in zip(part[0][1:], row[1:], strict=True):
            metric = METRIC_COLUMNS[column]
            match = DOC_CELL.fullmatch(cell)
            if match is None:
                problems.append(f"{name}: unreadable cell {cell!r}")
                continue
            truth = study().pair(a, b, metric)
            for field in ("mean", "low", "high", "a_wins", "b_wins", "ties"):
                source = truth[field]
                assert isinstance(source, Figure)
                if match[field] is not None and not agrees(match[field], source):
                    problems.append(f"{name}: {a} - {b}, {metric}, {field}: {match[field]} "
                                    f"against {source.value}")
            if DOC_VERDICTS.get(match["verdict"]) != truth["verdict"]:
                problems.append(f"{name}: {a} - {b}, {metric}: {match['verdict']!r} against "
                                f"{truth['verdict']!r}")
    missing = set(rows) - seen
    if missing:
        problems.append(f"{name}: the table {header!r} has lost its rows {sorted(missing)}")
    return problems


def test_the_study_file_says_which_command_wrote_it() -> None:
    first = raw("docs/results/paper-study.md").splitlines()[:3]
    assert first[0] == "# Study: paper-study"
    assert first[2].startswith("Written by `uv run dflog study recordings/paper-study.toml")


def test_the_readme_pair_table_is_the_study() -> None:
    problems = pair_table_problems("README.md", "DF against", {
        "`common-threshold`": ("df-bayes-trust", "common-threshold"),
        "`laser-confirmed`": ("df-bayes-trust", "laser-confirmed"),
        "the laser LGM alone": ("df-bayes-trust", "laser-only")})
    assert not problems, "\n".join(problems)


def test_the_study_doc_pair_table_is_the_study() -> None:
    problems = pair_table_problems("docs/study.md", "DF (bayes-trust) against", {
        "common-threshold, same fusion": ("df-bayes-trust", "common-threshold"),
        "laser-confirmed": ("df-bayes-trust", "laser-confirmed"),
        "the laser LGM alone": ("df-bayes-trust", "laser-only"),
        "common-threshold, both one reading per pose": ("df-one-reading",
                                                        "common-threshold-one-reading")})
    assert not problems, "\n".join(problems)


def test_the_readme_conventions_table_is_the_study() -> None:
    assert table(raw("README.md"), "family", "convention") == study().conventions_rows


def test_the_readme_table1_is_the_study() -> None:
    assert table(raw("README.md"), "room", "block") == study().table1_rows


def test_the_df_and_stepan_columns_of_table1_are_within_a_hundredth() -> None:
    rows = study().table1_rows
    gaps = [abs(Figure.parse(r[5].split(" ± ")[0]).value - Figure.parse(r[6].split(" ± ")[0]).value)
            for r in rows[1:]]
    assert max(gaps) < 0.01
    for name in ("README.md", "docs/study.md"):
        assert re.search(r"within 0\.01 of the common threshold's on every block|"
                         r"differ by less than 0\.01 on every block", doc(name)), name


STUDY_CLAIMS: list[Claim] = [
    ("README.md", "builds {} configurations on **{} rooms**",
     (lambda: exact(study().configurations), rooms)),
    ("README.md", "Means over the {} recordings (boundary F / exact-cell F1 / clamped MATCH): "
     "DF {} / {} / {}, common-threshold {} / {} / {}, laser-confirmed {} / {} / {}, laser alone "
     "{} / {} / {}.",
     (lambda: exact(study().recordings),
      *(mean(c, m) for c in ("df-bayes-trust", "common-threshold", "laser-confirmed",
                              "laser-only")
        for m in ("boundary_f_k1", "f1", "match_bits_clamped")))),
    ("README.md", "the common threshold makes the better map: boundary F {} [{}, {}], {} of {} "
     "rooms to the threshold",
     (pair("df-one-reading", "common-threshold-one-reading", "boundary_f_k1"),
      pair("df-one-reading", "common-threshold-one-reading", "boundary_f_k1", "low"),
      pair("df-one-reading", "common-threshold-one-reading", "boundary_f_k1", "high"),
      pair("df-one-reading", "common-threshold-one-reading", "boundary_f_k1", "b_wins"),
      rooms)),
    ("README.md", "its MATCH lead is gone ({}, inconclusive) and the laser alone has the better "
     "Brier ({}, {} rooms to {})",
     (df("laser-only", "match_bits_clamped"), df("laser-only", "brier_clamped"),
      df("laser-only", "brier_clamped", "b_wins"), df("laser-only", "brier_clamped", "a_wins"))),
    ("README.md", "The DF's raw MATCH lead ({}) is its fusion clamp",
     (df("laser-only", "match_bits"),)),
    ("README.md", "on the observable faces the DF's calibration wins again ({})",
     (convention("calibration", "MATCH, walls faces, clamp 0.02-0.98", "laser-only"),)),
    ("README.md", "to 0.5 and loses {} boundary F in all {} rooms; `max` loses {}.",
     (df("df-bayes", "boundary_f_k1"), df("df-bayes", "boundary_f_k1", "a_wins"),
      df("df-max", "boundary_f_k1"))),
    ("README.md", "is equivalent on the boundary score and loses {} exact-cell F1",
     (df("df-as-printed", "f1"),)),
    ("README.md", "(Table 1 below: K3, D1, D4 {}- {})",
     (lambda: lowest([study().block(r, b, c) for r, b in (("env5", "K3"), ("env6", "D1"),
                                                           ("env6", "D4"))
                      for c in ("common-threshold", "df-bayes-trust")]),
      lambda: highest([study().block(r, b, c) for r, b in (("env5", "K3"), ("env6", "D1"),
                                                            ("env6", "D4"))
                       for c in ("common-threshold", "df-bayes-trust")]))),
    ("README.md", "env1's window (P3) keeps {} now",
     (lambda: study().block("env1", "P3", "df-bayes-trust"),)),
    ("README.md", "`floor` loses exact-cell F1 to Murphy's literal formula in {} of {} rooms "
     "({}, not shown after Holm; its boundary F is {}, inconclusive), and the real-data defaults "
     "together lose {} exact-cell F1 against the old ones ({} of {} rooms)",
     (df("df-murphy", "f1", "b_wins"), rooms, df("df-murphy", "f1"),
      df("df-murphy", "boundary_f_k1"), df("df-paper-v1", "f1", sign=-1),
      df("df-paper-v1", "f1", "b_wins"), rooms)),
    # docs/study.md
    ("docs/study.md", "x five seeds and 30 generated rooms x one seed = {} recordings of {} "
     "rooms, {} configurations",
     (lambda: exact(study().recordings), rooms, lambda: exact(study().configurations))),
    ("docs/study.md", "simulating the {} recordings that are not shipped",
     (lambda: exact(study().recordings - 6),)),
    ("docs/study.md", "| `paper-as-printed` (-> 0.1) | {} [{}, {}] {}/{}/{} equivalent; {} [{}, "
     "{}] {}/{}/{} better; {} equivalent |",
     (*(df("df-as-printed", "boundary_f_k1", f) for f in ("mean", "low", "high", "a_wins",
                                                           "b_wins", "ties")),
      *(df("df-as-printed", "f1", f) for f in ("mean", "low", "high", "a_wins", "b_wins",
                                                "ties")),
      df("df-as-printed", "match_bits_clamped"))),
    ("docs/study.md", "`bayes-trust` (sonar ({}, {}), laser ({}, {}))",
     tuple(value(v) for v in (*SONAR_TRUST, *LASER_TRUST))),
    ("docs/study.md", "vs bayes: {} [{}, {}] {}/{}/{}, {}, {}, all better; vs layered: "
     "equivalent on geometry, clamped MATCH {} [{}, {}] {}/{}/{} better; vs max: {}, {}, {}, "
     "all better",
     (*(df("df-bayes", "boundary_f_k1", f) for f in ("mean", "low", "high", "a_wins", "b_wins",
                                                      "ties")),
      df("df-bayes", "f1"), df("df-bayes", "match_bits_clamped"),
      *(df("df-layered", "match_bits_clamped", f) for f in ("mean", "low", "high", "a_wins",
                                                             "b_wins", "ties")),
      df("df-max", "boundary_f_k1"), df("df-max", "f1"), df("df-max", "match_bits_clamped"))),
    ("docs/study.md", "DF - laser-confirmed: {}, {}, {}, all better",
     (df("laser-confirmed", "boundary_f_k1"), df("laser-confirmed", "f1"),
      df("laser-confirmed", "match_bits_clamped"))),
    ("docs/study.md", "floor - murphy: {} [{}, {}] {}/{}/{}, {} [{}, {}] {}/{}/{}, {}: all "
     "inconclusive after Holm",
     (*(df("df-murphy", m, f) for m in ("boundary_f_k1", "f1")
        for f in ("mean", "low", "high", "a_wins", "b_wins", "ties")),
      df("df-murphy", "match_bits_clamped"))),
    ("docs/study.md", "one - all: {} [{}, {}] {}/{}/{}, {}, {}: all worse",
     (*(pair("df-one-reading", "df-bayes-trust", "boundary_f_k1", f)
        for f in ("mean", "low", "high", "a_wins", "b_wins", "ties")),
      pair("df-one-reading", "df-bayes-trust", "f1"),
      pair("df-one-reading", "df-bayes-trust", "match_bits_clamped"))),
    ("docs/study.md", "default - paper-v1: {} [{}, {}] inconclusive; {} [{}, {}] {}/{}/{} "
     "worse; {} inconclusive",
     (*(df("df-paper-v1", "boundary_f_k1", f) for f in ("mean", "low", "high")),
      *(df("df-paper-v1", "f1", f) for f in ("mean", "low", "high", "a_wins", "b_wins",
                                              "ties")),
      df("df-paper-v1", "match_bits_clamped"))),
    ("docs/study.md", "it loses exact-cell F1 in {} of {} rooms and never wins",
     (df("df-as-printed", "f1", "a_wins"), rooms)),
    ("docs/study.md", "(paper-v1 wins it in {} of {} rooms)",
     (df("df-paper-v1", "f1", "b_wins"), rooms)),
    ("docs/study.md", "DF - common-threshold: equivalent under all {} geometric and all {} "
     "calibration conventions.",
     (sweep_count("common-threshold", "geometry"),
      sweep_count("common-threshold", "calibration"))),
    ("docs/study.md", "DF - laser-confirmed: calibration better under all {};",
     (sweep_count("laser-confirmed", "calibration"),)),
    ("docs/study.md", "the common threshold makes the better geometry ({} boundary F, {} of {} "
     "rooms)",
     (pair("df-one-reading", "common-threshold-one-reading", "boundary_f_k1"),
      pair("df-one-reading", "common-threshold-one-reading", "boundary_f_k1", "b_wins"),
      rooms)),
    ("docs/study.md", "(Table 1 blocks K3 {}, D1 {}, D4 {} (Stepan) and {} (DF))",
     (lambda: study().block("env5", "K3", "common-threshold"),
      lambda: study().block("env6", "D1", "common-threshold"),
      lambda: study().block("env6", "D4", "common-threshold"),
      lambda: study().block("env6", "D4", "df-bayes-trust"))),
    ("docs/study.md", "env1's window (P3) keeps {} ± {}.",
     (lambda: study().block("env1", "P3", "df-bayes-trust"),
      lambda: Figure.parse(next(r for r in study().table1_rows if r[1] == "P3")[6]
                           .split(" ± ")[1]))),
]


def test_the_study_figures_quoted_in_the_docs_are_the_study() -> None:
    problems = check(STUDY_CLAIMS)
    assert not problems, "\n".join(problems)


def test_the_study_claims_of_k3_and_d1_hold_for_both_maps() -> None:
    """docs/study.md: K3 and D1 'DF and Stepan alike'."""
    s = study()
    for room, block in (("env5", "K3"), ("env6", "D1")):
        assert s.block(room, block, "common-threshold") == s.block(room, block,
                                                                     "df-bayes-trust")


def test_the_ceilings_quoted_in_the_readme_are_the_metrics_doc() -> None:
    """README quotes the range of the ideal observer's exact-cell F1 from docs/metrics.md's
    ceiling table (which tests/test_perfect.py recomputes from the code)."""
    ceilings = table(raw("docs/metrics.md"), "room", "map")
    column = ceilings[0].index("F1 drawn")
    observed = [Figure.parse(r[column]) for r in ceilings[1:] if r[1] == "observed"]
    problems = check([
        ("README.md", "an ideal map of what the sensors could see scores only {}-{} on it",
         (lambda: lowest(observed), lambda: highest(observed))),
        ("docs/metrics.md", "scores exact-cell F1 {}-{} on the shipped rooms",
         (lambda: lowest(observed), lambda: highest(observed)))])
    assert not problems, "\n".join(problems)


# --- the real-data study -------------------------------------------------------------------------

def test_the_real_data_file_says_which_command_wrote_it() -> None:
    assert raw("docs/results/real-data.md").splitlines()[0].startswith(
        "Written by `uv run python scripts/real_data_study.py")


REAL_DATA_ROWS = {"**default**": "default", "paper-v1 (the old defaults)": "paper-v1",
                  "laser_no_return clear:5": "clear:5",
                  "clear-if-neighbours:5": "clear-if-neighbours:5",
                  "clear-if-neighbours:R": "clear-if-neighbours:R", "clear:R": "clear:R",
                  "laser_footprint wedge": "wedge", "laser_tolerance 0.05": "laser_tolerance 0.05"}
DRIVE_ROWS = {"**default** (ignore, floor)": "default (ignore, floor)", "paper-v1": "paper-v1",
              "ignore, murphy": "ignore, murphy", "clear:R, floor": "clear:R, floor",
              "clear:R, murphy": "clear:R, murphy"}


def _unbold(cell: str) -> str:
    return cell.replace("**", "")


def test_the_real_data_iou_table_is_the_script_output() -> None:
    documented = table(raw("docs/real-data.md"), "options", "intel")
    generated = {r[0]: r[1:] for r in real_data()["iou"][1:]}
    assert [_unbold(c) for c in documented[0][1:-1]] == real_data()["iou"][0][1:-1]
    assert [r[0] for r in documented[1:]] == list(REAL_DATA_ROWS)
    for row in documented[1:]:
        assert [_unbold(c) for c in row[1:]] == generated[REAL_DATA_ROWS[row[0]]], row[0]


def test_the_real_data_drive_table_is_the_script_output() -> None:
    documented = table(raw("docs/real-data.md"), "options",
                       "swept floor occupied env1 / env2 / env3 / env4")
    generated = {r[0]: r[1:] for r in real_data()["drives"][1:]}
    assert [r[0] for r in documented[1:]] == list(DRIVE_ROWS)
    for row in documented[1:]:
        assert [_unbold(c) for c in row[1:]] == generated[DRIVE_ROWS[row[0]]], row[0]


def test_the_real_data_figures_quoted_in_the_docs_are_the_script_output() -> None:
    default_near, default_exact = ious("default", 1), ious("default", 0)
    swept, corridor = (lambda v: drive(v, 1)), (lambda v: drive(v, 2))
    grids = real_data()["grids"]
    claims: list[Claim] = [
        ("README.md", "IoU of occupied cells {}-{} at 1-cell tolerance and {}-{} on exact cells",
         (lambda: lowest(default_near), lambda: highest(default_near),
          lambda: lowest(default_exact), lambda: highest(default_exact))),
        ("README.md", "the default sonar LGM leaves {}-{}% of the floor the robot swept",
         (lambda: lowest(swept("default (ignore, floor)")),
          lambda: highest(swept("default (ignore, floor)")))),
        ("README.md", "Murphy's literal Region II leaves {}-{}% in env1-env3 ({}% in the "
         "cluttered env4)",
         (lambda: lowest(swept("ignore, murphy")[:3]),
          lambda: highest(swept("ignore, murphy")[:3]), lambda: swept("ignore, murphy")[3])),
        ("README.md", "the default leaves {}-{}% against `murphy`'s {}-{}%",
         (lambda: lowest(corridor("default (ignore, floor)")),
          lambda: highest(corridor("default (ignore, floor)")),
          lambda: lowest(corridor("ignore, murphy")),
          lambda: highest(corridor("ignore, murphy")))),
        ("docs/real-data.md", "(ACES's corridors: {} / {} with the wedge, {} / {} on the axis)",
         (lambda: iou("wedge", "aces", 0), lambda: iou("wedge", "aces", 1),
          lambda: iou("default", "aces", 0), lambda: iou("default", "aces", 1))),
        ("docs/real-data.md", "clear:5 costs up to {} at 1 cell, clear:R up to {})",
         (lambda: exact(max(d.value - v.value for d, v in zip(default_near, ious("clear:5", 1),
                                                               strict=True))),
          lambda: exact(max(d.value - v.value for d, v in zip(default_near, ious("clear:R", 1),
                                                               strict=True))))),
        ("docs/real-data.md", "0.05 m gives the best 1-cell IoU (worst {}) but fails the "
         "exact-cell bar on orebro ({}); 0.0354 m keeps both (worst {} / {})",
         (lambda: iou("laser_tolerance 0.05", "min", 1),
          lambda: iou("laser_tolerance 0.05", "orebro", 0),
          lambda: iou("default", "min", 0), lambda: iou("default", "min", 1))),
        ("docs/real-data.md", "Intel's grid went from 2516 x 2521 cells (the pose box grown by "
         "the 50 m maximum range) to {} x {}; the largest of the six is orebro's {} x {}.",
         (lambda: exact(grids["intel"][0]), lambda: exact(grids["intel"][1]),
          lambda: exact(grids["orebro"][0]), lambda: exact(grids["orebro"][1]))),
        ("docs/real-data.md", "`floor`'s advantage there is the corridor's ({}% against {}%)",
         (lambda: corridor("default (ignore, floor)")[3],
          lambda: corridor("ignore, murphy")[3])),
        ("docs/real-data.md", "`floor` finds fewer wall cells than `murphy` (sonar F1 {} against "
         "{}, the fused map's {} against {} on these drives)",
         (lambda: drive("default (ignore, floor)", 3)[0], lambda: drive("ignore, murphy", 3)[0],
          lambda: drive("default (ignore, floor)", 5)[0],
          lambda: drive("ignore, murphy", 5)[0])),
        ("docs/real-data.md", "the sonar's MATCH is better ({} against {})",
         (lambda: drive("default (ignore, floor)", 6)[0],
          lambda: drive("ignore, murphy", 6)[0])),
        ("docs/real-data.md", "the laser LGM (F1 {} against {} on the drives",
         (lambda: drive("default (ignore, floor)", 4)[0], lambda: drive("paper-v1", 4)[0])),
        ("docs/real-data.md", "the fused map on the drives (F1 {} against {})",
         (lambda: drive("default (ignore, floor)", 5)[0], lambda: drive("paper-v1", 5)[0])),
    ]
    problems = check(claims)
    assert not problems, "\n".join(problems)


def test_the_readme_history_of_the_real_logs_is_the_real_data_doc() -> None:
    """The scores before the real-data work cannot be rerun (the old importer is gone); the
    README quotes their range from docs/real-data.md, which lists them log by log."""
    before = re.search(r"Before this work \(the old defaults and the old importer\) the logs "
                       r"scored: (.*?) \(the two importer", doc("docs/real-data.md"))
    assert before, "docs/real-data.md has lost its scores before this work"
    scores = re.findall(rf"\w+ ({NUMBER}) / ({NUMBER})", before[1])
    assert len(scores) == 6
    exact0 = [Figure.parse(a) for a, _ in scores]
    near = [Figure.parse(b) for _, b in scores]
    problems = check([("README.md", "The first defaults scored {}-{} and {}-{}",
                       (lambda: lowest(near), lambda: highest(near), lambda: lowest(exact0),
                        lambda: highest(exact0)))])
    assert not problems, "\n".join(problems)


def test_the_real_log_bars_quoted_are_the_tests() -> None:
    bars = raw("tests/test_real_logs.py")
    near = re.search(rf"assert near >= ({NUMBER})", bars)[1]
    exact_bar = re.search(rf"assert exact >= ({NUMBER})", bars)[1]
    problems = check([
        ("README.md", "(`tests/test_real_logs.py` holds them to {} and {})",
         (printed(float(near), 2), printed(float(exact_bar), 2))),
        ("docs/real-data.md", "`tests/test_real_logs.py` asserts IoU >= {} at 1 cell and >= {} "
         "at 0 on all six",
         (printed(float(near), 2), printed(float(exact_bar), 2)))])
    assert not problems, "\n".join(problems)


# --- benchmarks ----------------------------------------------------------------------------------

def quoted_within_rounding(shown: str, actual: float) -> bool:
    """Whether ``shown`` ("61", "0.045", "4e-14") is ``actual`` rounded to the digits shown."""
    mantissa, _, exponent = shown.partition("e")
    decimals = len(mantissa.partition(".")[2])
    unit = 10.0 ** (int(exponent or 0) - decimals)
    return abs(float(shown) - actual) <= unit / 2 * (1 + 1e-9)


def test_the_readme_speed_table_is_the_committed_bench_run() -> None:
    """Every figure of README Speed is a key of docs/results/bench.json (one `dflog bench
    --json`, written whole) at the digits it is quoted to."""
    run = json.loads(raw("docs/results/bench.json"))
    speed = table(raw("README.md"), "key", "measured", "target", "what")
    checked = 0
    for row in speed[1:]:
        keys = re.findall(r"`(\w+)`", row[0])
        values = [v.strip() for v in row[1].split("/")]
        assert len(keys) == len(values), f"README Speed row {row[0]}: keys and figures differ"
        for key, shown in zip(keys, values, strict=True):
            assert key in run, f"README Speed quotes {key}, not in docs/results/bench.json"
            assert quoted_within_rounding(shown, run[key]), (
                f"README Speed: {key} = {shown}, the bench run says {run[key]!r}")
            checked += 1
    assert checked >= 20


def test_bench_figures_are_quoted_in_one_place() -> None:
    """Other docs point at the README's Speed table instead of quoting another run."""
    for name, key in (("docs/study.md", "study_builds_per_s"),
                      ("docs/real-data.md", "carmen_build_ratio_vs_octomap")):
        text = doc(name)
        assert key in text, f"{name} no longer names {key}"
        assert "README" in text and "Speed" in text, f"{name}: no pointer to README, Speed"
    assert not re.search(r"\d builds/s", doc("docs/study.md"))
    assert not re.search(r"measured \d+\.\d+ \(dflog", doc("docs/real-data.md"))


# --- constants of the code -----------------------------------------------------------------------

def test_build_config_defaults_in_the_docs_are_the_code() -> None:
    import dataclasses

    from analysis.rebuild import BuildConfig
    from analysis.sensor_model import LASER_TOLERANCE_M, SONAR_TOLERANCE_M

    defaults = BuildConfig()
    fields = {f.name for f in dataclasses.fields(BuildConfig)}
    keys = table(raw("docs/build-config.md"), "key", "TOML type", "default", "meaning")
    problems = []
    for row in keys[1:]:
        key = row[0].strip("`[]")
        if key not in fields:
            problems.append(f"docs/build-config.md: {key} is no BuildConfig key")
            continue
        documented, actual = row[2], getattr(defaults, key)
        if (m := re.fullmatch(r'`"(.*)"`', documented)) is not None:
            ok = m[1] == actual
        elif re.fullmatch(NUMBER, documented):
            ok = agrees(documented, exact(actual))
        elif documented in ("true", "false"):
            ok = (documented == "true") is actual
        elif (m := re.fullmatch(rf"\[({NUMBER}), ({NUMBER})\]", documented)) is not None:
            ok = tuple(float(v) for v in m.groups()) == tuple(actual)
        else:
            continue  # a default in words: checked below where it holds a number
        if not ok:
            problems.append(f"docs/build-config.md: {key} default {documented}, the code "
                            f"{actual!r}")
    problems += check([
        ("docs/build-config.md", "| `sonar_tolerance` | number (m) | {} m or half a cell's "
         "diagonal", (value(SONAR_TOLERANCE_M),)),
        ("docs/build-config.md", "| `laser_tolerance` | number (m) | {} m or half a cell's "
         "diagonal", (value(LASER_TOLERANCE_M),)),
        ("docs/real-data.md", "The sensors' own values: {} m for the sonar (unchanged), {} m for "
         "the laser", (value(SONAR_TOLERANCE_M), value(LASER_TOLERANCE_M))),
        ("docs/real-data.md", "At {} m cells the laser's half-width is {} m",
         (value(defaults.resolution), value(defaults.resolution * math.sqrt(2) / 2))),
        ("docs/real-data.md", "up to half a diagonal ({} cell) away",
         (value(math.sqrt(2) / 2),)),
    ])
    assert not problems, "\n".join(problems)


def test_option_defaults_quoted_in_the_docs_are_the_code() -> None:
    from analysis.options import ConventionalParams

    conventional = ConventionalParams()
    problems = check([
        ("README.md", "one {}/{} pair for both sensors, same fusion",
         (value(conventional.t_free), value(conventional.t_occ))),
        ("README.md", "the laser confirms sonar occupancy within {} x {} cells",
         (value(conventional.neighbourhood), value(conventional.neighbourhood))),
        ("docs/study.md", "(one {}/{} pair on both LGMs, then the DF's fusion)",
         (value(conventional.t_free), value(conventional.t_occ))),
        ("docs/study.md", "`laser-confirmed` (k = {});", (value(conventional.neighbourhood),)),
        ("docs/build-config.md", "| `sonar_trust` | list of 2 numbers | [{}, {}]",
         tuple(value(v) for v in SONAR_TRUST)),
    ])
    assert LASER_TRUST[1] == pytest.approx(0.98)  # "eq. 2's max_occupied (0.98)", docs/study.md
    assert "the laser's are eq. 2's max_occupied (0.98)" in doc("docs/study.md")
    assert not problems, "\n".join(problems)


def test_metric_constants_in_the_docs_are_the_code() -> None:
    from analysis.align import MAX_RESOLUTION_RATIO
    from analysis.match import MATCH_CLAMP
    from analysis.metrics import BOUNDARY_TOLERANCES, MetricOptions
    from analysis.observable import HEADING_QUANTUM_RAD, POSE_QUANTUM_M
    from analysis.register import CANDIDATES, COARSE_CELLS

    options = MetricOptions()
    low, high = MATCH_CLAMP
    problems = check([
        ("docs/metrics.md", "clamp to [{}, {}] (`analysis/match.py`) | {} |",
         (value(low), value(high), value(1 + math.log2(high)))),
        ("docs/metrics.md", "equals `1 - match_bits` | {} |", (value(-math.log2(high)),)),
        ("docs/metrics.md", "a certainly wrong cell costs {} bits against 1 for a right one",
         (value(-(1 + math.log2(low))),)),
        ("docs/metrics.md", "`#{c in M : d_T(c) <= n} / #T`, `n = {}` cells",
         (value(options.near_wall_cells),)),
        ("docs/metrics.md", "(centre to centre, default {}, `MetricOptions.near_wall_cells`)",
         (value(options.near_wall_cells),)),
        ("docs/metrics.md", "(defaults `a = {}`, `b = {}` cells",
         (value(options.double_boundary_min_cells), value(options.double_boundary_max_cells))),
        ("docs/metrics.md", "(`MetricOptions.clamp`, default [{}, {}]",
         tuple(value(v) for v in options.clamp)),
        ("docs/metrics.md", "within a factor {} of each other", (value(MAX_RESOLUTION_RATIO),)),
        ("docs/metrics.md", "the poses are quantised to {} cm and {} degree",
         (value(POSE_QUANTUM_M * 100), value(math.degrees(HEADING_QUANTUM_RAD)))),
        ("docs/metrics.md", "map's span, over {} cells)", (value(COARSE_CELLS),)),
    ])
    assert "the six best rotations" in doc("docs/metrics.md") and CANDIDATES == 6
    tolerances = re.search(r"tolerance `k` cells \(`k = ([\d, ]+)`", doc("docs/metrics.md"))
    assert tolerances and tuple(int(k) for k in tolerances[1].split(", ")) == BOUNDARY_TOLERANCES
    assert not problems, "\n".join(problems)


def test_real_data_and_importer_constants_in_the_docs_are_the_code() -> None:
    from analysis.kernel_loader import AXIS_COST_PER_WINDOW_CELL
    from analysis.octomap_reference import FAR_M, MAX_RANGE_M, MIN_RANGE_M
    from analysis.rebuild.config import EXTENT_MARGIN_CELLS
    from analysis.rebuild.plan import BYTES_PER_CELL
    from dflog.recording.writer import IMPORTED_CHUNK_BYTES, IMPORTED_CHUNK_SPAN_NS
    from recorders.importers import MAX_LISTED_PROBLEMS
    from recorders.importers.bag_rings import FIT_TOLERANCE_M
    from recorders.importers.carmen import (
        CORRECTED_DEVIATION_M,
        DEFAULT_FOV_DEG,
        DEFAULT_MAX_RANGE_M,
        SCALE_TOP_REPEATS,
        SCALE_TOP_SHARE,
        SYNTHETIC_STEP_NS,
    )
    from recorders.importers.rosbag import NO_ECHO_TOLERANCE_M, RING_BETA_DEG, RING_MAX_OFF_RAY_M

    assert EXTENT_MARGIN_CELLS == 2 and "two cells to spare" in doc("docs/real-data.md")
    assert IMPORTED_CHUNK_SPAN_NS == 60_000_000_000 and IMPORTED_CHUNK_BYTES == 1024 * 1024
    assert "the importers close chunks at a minute or 1 MiB" in doc("docs/real-data.md")
    # Murphy's Region II at the cone's edge (|alpha| = beta): P(s|Empty) = ((R - r)/R)/2.
    region_two = check([("docs/real-data.md", "(P(s|Empty) = {} at r = {} m on the cone's edge "
                         "with R = {} m)", (lambda: exact((6.45 - 5.0) / 6.45 / 2),
                                            printed(5.0, 0), printed(6.45, 2)))])
    problems = region_two + check([
        ("docs/real-data.md", "({} m < r < the log's no-return value and r < {} m) from the "
         "line's pose, maximum range {} m", (value(MIN_RANGE_M), value(FAR_M),
                                               value(MAX_RANGE_M))),
        ("docs/real-data.md", "`kernel_loader.AXIS_COST_PER_WINDOW_CELL`", ()),
        ("docs/real-data.md", "{} is still the best of", (value(AXIS_COST_PER_WINDOW_CELL),)),
        ("docs/real-data.md", "which the {} m default took for echoes",
         (value(DEFAULT_MAX_RANGE_M),)),
        ("docs/real-data.md", "a largest reading that recurs (>= {} times) marks the top of the "
         "scale, and readings within {}% of it", (value(SCALE_TOP_REPEATS),
                                                   value(SCALE_TOP_SHARE * 100))),
        ("docs/importers.md", "(the first {} are listed, all are counted)",
         (value(MAX_LISTED_PROBLEMS),)),
        ("docs/importers.md", "(degrees, default {})", (value(DEFAULT_FOV_DEG),)),
        ("docs/importers.md", "the ROBOTLASER field, or {} m;", (value(DEFAULT_MAX_RANGE_M),)),
        ("docs/importers.md", "whose largest reading recurs ({} times or more)",
         (value(SCALE_TOP_REPEATS),)),
        ("docs/importers.md", "readings within {}% of that largest one",
         (value(SCALE_TOP_SHARE * 100),)),
        ("docs/importers.md", "is placed {} ms after the", (value(SYNTHETIC_STEP_NS / 1e6),)),
        ("docs/importers.md", "more than {} cm (median) from the raw odometry",
         (value(CORRECTED_DEVIATION_M * 100),)),
        ("docs/importers.md", "Beta is then {} degrees", (value(RING_BETA_DEG),)),
        ("docs/importers.md", "{} cm of the sonar's axis", (value(FIT_TOLERANCE_M * 100),)),
        ("docs/importers.md", "A reading within {} mm of the maximum is a no-echo",
         (value(NO_ECHO_TOLERANCE_M * 1000),)),
        ("docs/importers.md", "(rms over {} cm off it)", (value(RING_MAX_OFF_RAY_M * 100),)),
        ("docs/rig.md", "lists the first {} malformed rows", (value(MAX_LISTED_PROBLEMS),)),
        ("docs/python-api.md", "`analysis.rebuild.plan.BYTES_PER_CELL`, {} bytes a cell",
         (value(BYTES_PER_CELL),)),
    ])
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("quoted, source, ok", [
    ("0.158", Figure(0.1578, 4), True), ("0.157", Figure(0.1578, 4), False),
    ("-0.0000", Figure(-0.00004, 5), True), ("29", Figure(29, 0), True),
    ("28", Figure(29, 0), False), ("0.03", Figure(0.027, 3), True),
    ("0.98", exact(0.98), True), ("0.9", exact(0.98), False), ("0.070", Figure(0.07, 2), True),
])
def test_a_figure_agrees_only_at_its_precision(quoted: str, source: Figure, ok: bool) -> None:
    assert agrees(quoted, source) is ok


METADATA_RECORDS = {"dflog.import", "dflog.rig", "dflog.cut"}  # record names, not code
OWNED_DOCS = ("README.md", "docs/study.md", "docs/real-data.md", "docs/metrics.md",
              "docs/build-config.md", "docs/importers.md", "docs/rig.md")


def test_the_code_names_the_docs_quote_exist() -> None:
    """A constant quoted by name (`analysis.kernels.AXIS_COST_PER_WINDOW_CELL`) is where the doc
    says: a name moved in the code is moved in the doc too."""
    import importlib

    missing = []
    for name in OWNED_DOCS:
        for dotted in sorted(set(re.findall(r"`((?:analysis|dflog|recorders)\.[\w.]+)`?",
                                            raw(name))) - METADATA_RECORDS):
            parts = dotted.rstrip(".").split(".")
            for split in range(len(parts), 0, -1):
                try:
                    obj = importlib.import_module(".".join(parts[:split]))
                    break
                except ImportError:
                    continue
            try:
                for attr in parts[split:]:
                    obj = getattr(obj, attr)
            except AttributeError:
                missing.append(f"{name}: {dotted}")
    assert not missing, "\n".join(missing)


def test_the_verdicts_the_docs_state_in_words_are_the_study() -> None:
    s = study()
    metrics = sorted({m for _, _, m in s.pairs})
    # "Against the paper's own baseline the DF is equivalent, on every metric, tied in every
    # room on every metric but exact-cell F1 (3 of 36 rooms to the threshold) ... within a
    # hundredth (0.005 exact-cell F1 at most, a thousandth on the other scores). So do the
    # 0.3/0.7 and 0.45/0.55 threshold pairs."
    same = [s.pair("df-bayes-trust", "common-threshold", m) for m in metrics]
    assert all(r["verdict"] == "equivalent" for r in same)
    untied = {m: r for m, r in zip(metrics, same, strict=True)
              if r["ties"].value != s.rooms}  # type: ignore[union-attr]
    assert list(untied) == ["f1"] and untied["f1"]["b_wins"].value == 3  # type: ignore[union-attr]
    conventions = [v for (_, _, label), (v, _) in s.conventions.items()
                   if label == "df-bayes-trust - common-threshold"]
    assert all(verdict == "equivalent" for (_, _, label), (_, verdict) in s.conventions.items()
               if label == "df-bayes-trust - common-threshold")
    gaps = [abs(r["mean"].value) for r in same] + [abs(v.value) for v in conventions]  # type: ignore[union-attr]
    assert max(gaps) < 0.01 and agrees("0.005", exact(max(gaps)))
    others = [abs(r["mean"].value) for m, r in zip(metrics, same, strict=True)  # type: ignore[union-attr]
              if m != "f1"] + [abs(v.value) for (_, c, label), (v, _) in s.conventions.items()
                               if label == "df-bayes-trust - common-threshold"
                               and not c.startswith("exact-cell F1")]
    assert max(others) < 0.0015
    for b in ("common-threshold-0.3-0.7", "common-threshold-0.45-0.55"):
        assert all(s.pair("df-bayes-trust", b, m)["verdict"] == "equivalent" for m in metrics)
    readme = doc("README.md")
    assert ("tied in every room on every metric but exact-cell F1 (3 of 36 rooms to the "
            "threshold)") in readme
    assert "to within a hundredth (0.005 exact-cell F1 at most, a thousandth on the" in readme
    assert "equivalent within a hundredth on every score and every convention" in doc(
        "docs/study.md")
    # docs/study.md: "Against `laser-confirmed` the DF wins on every score."
    assert all(s.pair("df-bayes-trust", "laser-confirmed", m)["verdict"] == "a better"
               for m in metrics)
    assert "Against `laser-confirmed` the DF wins on every score." in doc("docs/study.md")


def test_the_built_in_rigs_are_as_docs_rig_md_says() -> None:
    import tomllib

    rows = table(raw("docs/rig.md"), "name", "robot", "sonars", "geometry from")
    folder = REPO / "dflog" / "world" / "robots"
    assert sorted(r[0].strip("`") for r in rows[1:]) == sorted(p.stem
                                                             for p in folder.glob("*.toml"))
    cone = re.search(rf"beta ({NUMBER}) degrees and ({NUMBER})-({NUMBER}) m, Stage's Pioneer "
                     r"sonar", doc("docs/rig.md"))
    assert cone, "docs/rig.md no longer gives the built-in rigs' cone and ranges"
    for row in rows[1:]:
        rig = tomllib.loads((folder / f"{row[0].strip('`')}.toml").read_text(encoding="utf-8"))
        sonars = rig["sonar"]
        assert len(sonars) == int(row[2]), row[0]
        for sonar in sonars:
            assert (sonar["beta_deg"], sonar["min_range"], sonar["max_range"]) == tuple(
                float(v) for v in cone.groups()), row[0]


STATIONS = {"default": "stations-default.csv", "paper-v1": "stations-paper-v1.csv",
            "default, readings_per_pose 1": "stations-readings-per-pose-1.csv"}


@cache
def stations(variant: str) -> dict[tuple[str, str], float]:
    """MATCH (bits per cell) per (room, grid) of the shipped stop-and-go rooms, from the
    `dflog metrics` output docs/results/README.md names."""
    import csv

    with (RESULTS / STATIONS[variant]).open(encoding="utf-8", newline="") as f:
        return {(r["environment"], r["grid"]): float(r["value"]) for r in csv.DictReader(f)
                if r["metric"] == "match_bits"}


def test_the_stations_match_table_is_dflog_metrics() -> None:
    documented = table(raw("docs/real-data.md"), "options", "env1", "env2", "env3", "env4")
    assert [r[0] for r in documented[1:]] == list(STATIONS)
    problems = []
    for row in documented[1:]:
        for room, cell in zip(documented[0][1:], row[1:], strict=True):
            for grid, quoted in zip(("sonar", "laser", "fused"), cell.split(" / "), strict=True):
                if not agrees(quoted, exact(stations(row[0])[(room, grid)])):
                    problems.append(f"docs/real-data.md: {row[0]}, {room}, {grid}: {quoted} "
                                    f"against {stations(row[0])[(room, grid)]:+.4f}")
    rooms_ = ("env1", "env2", "env3", "env4")

    def gain(grid: str) -> list[float]:
        return [stations("default")[(r, grid)] - stations("paper-v1")[(r, grid)] for r in rooms_]

    problems += check([
        ("docs/real-data.md", "MATCH up to {} lower on the stations",
         (lambda: exact(-min(gain("laser"))),)),
        ("docs/real-data.md", "the fused map's MATCH is the same or higher ({} to {})",
         (lambda: exact(min(gain("fused"))), lambda: exact(max(gain("fused"))))),
        ("docs/real-data.md", "The sonar gains a lot (MATCH {} to {} bits per cell)",
         (lambda: exact(min(gain("sonar"))), lambda: exact(max(gain("sonar"))))),
    ])
    assert not problems, "\n".join(problems)


def test_the_option_names_quote_no_study_figure() -> None:
    """analysis/options.py says which study chose a default and where its numbers are; it
    quotes none of them (a third copy of the fusion comparison once disagreed with two)."""
    text = raw("analysis/options.py")
    assert "docs/study.md" in text or "docs/results/paper-study.md" in text
    figures = re.findall(r"[+-]\d\.\d{3}|\[[+-]?\d\.\d+, [+-]?\d\.\d+\]|\d+/\d+/\d+", text)
    assert not figures, f"analysis/options.py quotes study figures: {figures}"
