"""The spec of a declared experiment (``dflog study SPEC.toml``), read and checked before
anything is simulated, built or written.

The spec (TOML; paths are relative to the spec's folder; docs/study.md has every key)::

    [study]
    name = "paper-study"
    description = "..."                       # optional
    metrics = ["boundary_f_k1", "f1", "match_bits_clamped"]   # of analysis.metrics
    resamples = 10000                         # bootstrap resamples (optional)
    seed = 0                                  # bootstrap seed (optional)

    [evaluation]                              # how the maps are scored (optional)
    clamp = [0.02, 0.98]
    walls = "drawn"                           # or "faces"
    margins = { boundary_f_k1 = 0.01 }
    sweep = { walls = ["drawn", "faces"], clamp = [[0.001, 0.999], [0.02, 0.98]] }

    [base]                                    # BuildConfig keys every configuration starts from
    resolution = 0.05

    [[configuration]]                         # one per map-making reading
    name = "paper"
    grid = "fused"                            # the grid judged (default fused), REPORT_GRIDS
    fusion = "bayes-trust"                    # any BuildConfig key, over [base]

    [recordings]
    files = ["../runs/"]                      # .mcap files, folders, globs (optional)
    rooms = ["env1", "env2"]                  # shipped simulator rooms (optional)...
    seeds = [1, 2, 3]                         # ...each simulated with every seed
    generated_rooms = 30                      # rooms random:1..30 (optional)...
    generated_seeds = [1]                     # ...each simulated with every one of these

    [[pair]]                                  # a paired comparison: a - b
    a = "paper"
    b = "common-threshold"
    primary = true                            # declared before the results (not adjusted)

An unknown key, configuration, grid, metric or room, or a configuration ``check_config``
refuses, is a DflogError naming the file and the key; a build key is checked by name and type
as a BUILD.toml's is, in the same words (``analysis.rebuild.config_file.check_build_table``).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.metrics import metric_names
from analysis.rebuild import REPORT_GRIDS, BuildConfig, check_config
from analysis.rebuild.config_file import check_build_table
from analysis.stats import DEFAULT_RESAMPLES, DEFAULT_SEED
from dflog.errors import DflogError
from dflog.world.environments import shipped_environments
from dflog.world.files import read_text

SECTIONS = {"study", "base", "configuration", "recordings", "pair", "evaluation"}
STUDY_KEYS = {"name", "description", "metrics", "resamples", "seed"}
RECORDING_KEYS = {"files", "rooms", "seeds", "generated_rooms", "generated_seeds"}
PAIR_KEYS = {"a", "b", "primary"}
EVALUATION_KEYS = {"clamp", "walls", "alpha", "margins", "sweep"}
SWEEP_KEYS = {"clamp", "walls"}
DEFAULT_METRICS = ("boundary_f_k1", "f1", "chamfer_m", "brier_clamped", "match_bits_clamped")
WALL_CONVENTIONS = ("drawn", "faces")
GENERATED_PREFIX = "random:"
DEFAULT_GRID = "fused"
CONFIGURATION_KEYS = ("name", "grid")  # a configuration's own keys, besides BuildConfig's
# Keys that change only what is derived from the LGMs, not the LGMs themselves.
POST_LGM_KEYS = frozenset({"filter_preset", "fusion", "conventional", "conventional_baseline",
                           "sonar_trust", "laser_trust"})
# A study scores final maps; the snapshot schedule is not a reading of the paper.
FIXED_KEYS = {"snapshot": "end"}

Options = tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Configuration:
    """A named reading: BuildConfig keyword arguments (over the base) and the grid judged."""

    name: str
    grid: str
    options: Options


@dataclass(frozen=True)
class Evaluation:
    """How the maps are scored (the spec's ``[evaluation]``), every choice named.

    ``clamp``: the bounds every map's probabilities go through before ``match_bits_clamped`` and
    ``brier_clamped``; ``walls``: the truth of the exact-cell and probabilistic metrics,
    ``drawn`` (every cell of the blueprint's walls) or ``faces`` (only the observable faces are
    walls, the cells behind them unscored); ``alpha``: the tests' level; ``margins``: metric ->
    the difference within which two configurations tie (wins, equivalence tests; 0 when not
    given); ``sweep_clamps``, ``sweep_walls``: the conventions of the sensitivity table (each
    boundary tolerance k = 0..3 is swept too: those scores are always computed).
    """

    clamp: tuple[float, float] = (0.02, 0.98)
    walls: str = "drawn"
    alpha: float = 0.05
    margins: tuple[tuple[str, float], ...] = ()
    sweep_clamps: tuple[tuple[float, float], ...] = ((0.001, 0.999), (0.02, 0.98), (0.2, 0.8))
    sweep_walls: tuple[str, ...] = WALL_CONVENTIONS

    def margin(self, metric: str) -> float:
        """The tie margin of ``metric`` (0 when the spec gives none)."""
        return dict(self.margins).get(metric, 0.0)


@dataclass(frozen=True)
class StudySpec:
    """A checked spec (``load_spec``)."""

    source: str
    name: str
    description: str
    metrics: tuple[str, ...]
    configurations: tuple[Configuration, ...]
    files: tuple[str, ...]          # as given, resolved against the spec's folder
    rooms: tuple[str, ...]          # shipped simulator rooms, each simulated with every seed
    seeds: tuple[int, ...]
    pairs: tuple[tuple[str, str], ...]
    resamples: int = DEFAULT_RESAMPLES
    seed: int = DEFAULT_SEED
    generated_rooms: int = 0        # rooms random:1..N (dflog.world.generated)...
    generated_seeds: tuple[int, ...] = ()   # ...each simulated with every one of these seeds
    primary: tuple[tuple[str, str], ...] = ()   # the pairs declared primary (not Holm-adjusted)
    evaluation: Evaluation = field(default_factory=Evaluation)

    @property
    def generated(self) -> tuple[str, ...]:
        """The generated rooms' names, ``random:1`` ... ``random:N``."""
        return tuple(f"{GENERATED_PREFIX}{n}" for n in range(1, self.generated_rooms + 1))


def load_spec(path: str | Path, base: dict[str, Any] | None = None) -> StudySpec:
    """Read and check a study spec; DflogError naming the file and the key on bad input.
    ``base``: BuildConfig keyword arguments under the spec's ``[base]`` (which overrides them;
    ``dflog study --config BUILD.toml``)."""
    path = Path(path)
    # read_text refuses a FIFO, a device or a folder instead of waiting on it.
    text = read_text(path, "study spec", DflogError)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise DflogError(f"{path}: not a readable TOML study spec ({error})") from None
    return parse_spec(data, str(path), path.parent, base)


def parse_spec(data: dict[str, Any], source: str, folder: Path = Path("."),
               base: dict[str, Any] | None = None) -> StudySpec:
    """A checked spec from parsed TOML; ``source`` names the file in errors; ``base`` as for
    ``load_spec``. Each section is read by its own ``_SpecReader`` method."""
    reader = _SpecReader(source)
    reader.check_keys(data, SECTIONS, "the spec")
    name, description, metrics, resamples, seed = reader.study(data.get("study", {}))
    configurations = reader.configurations(data, base or {})
    files, rooms, seeds, generated, generated_seeds = reader.recordings(
        data.get("recordings", {}), folder)
    pairs, primary = reader.pairs(data.get("pair", []), {c.name for c in configurations})
    evaluation = _evaluation(data.get("evaluation", {}), reader.check_keys, reader.fail)
    return StudySpec(source, name, description, metrics, configurations, files, rooms,
                     seeds if rooms else (), pairs, resamples, seed, generated,
                     generated_seeds if generated else (), primary, evaluation)


class _SpecReader:
    """The checks of one spec file: each error names ``source`` and the key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, message: str) -> DflogError:
        return DflogError(f"{self.source}: {where}: {message}")

    def check_keys(self, table: object, allowed: set[str] | tuple[str, ...],
                   where: str) -> dict:
        if not isinstance(table, dict):
            raise self.fail(where, "expected a table")
        unknown = sorted(set(table) - set(allowed))
        if unknown:
            raise self.fail(where, f"unknown key {unknown[0]!r}, expected one of "
                                   f"{', '.join(sorted(allowed))}")
        return table

    def study(self, table: object) -> tuple[str, str, tuple[str, ...], int, int]:
        """[study]: name, description, metrics, resamples, seed."""
        fail = self.fail
        study = self.check_keys(table, STUDY_KEYS, "[study]")
        name = study.get("name", Path(self.source).stem)
        description = study.get("description", "")
        for key, value in (("name", name), ("description", description)):
            if not isinstance(value, str):
                raise fail(f"[study] {key}", f"{value!r}, expected a string")
        metrics = study.get("metrics", list(DEFAULT_METRICS))
        if not (isinstance(metrics, list) and metrics):
            raise fail("[study] metrics", f"{metrics!r}, expected a list of metric names")
        for metric in metrics:
            if metric not in metric_names():
                raise fail("[study] metrics", f"unknown metric {metric!r}, expected one of "
                                              f"{', '.join(metric_names())}")
        resamples = study.get("resamples", DEFAULT_RESAMPLES)
        seed = study.get("seed", DEFAULT_SEED)
        for key, value, least in (("resamples", resamples, 1), ("seed", seed, 0)):
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise fail(f"[study] {key}", f"{value!r}, expected an integer >= {least}")
        return name, description, tuple(metrics), resamples, seed

    def configurations(self, data: dict[str, Any],
                       base: dict[str, Any]) -> tuple[Configuration, ...]:
        """[base] and [[configuration]]: each configuration's whole, checked build options."""
        fail = self.fail
        given_base = {k: v for k, v in base.items() if k not in FIXED_KEYS}
        shared = {**given_base, **self.build_options(data.get("base", {}), "[base]")}
        tables = data.get("configuration", [])
        if not (isinstance(tables, list) and tables):
            raise fail("[[configuration]]", "expected at least one configuration table")
        configurations: list[Configuration] = []
        for index, table in enumerate(tables):
            where = f"configuration[{index}]"
            if not isinstance(table, dict):
                raise fail(where, "expected a table")
            config_name = table.get("name")
            if not isinstance(config_name, str) or not config_name:
                raise fail(f"{where} name", f"{config_name!r}, expected a non-empty string")
            where = f"configuration {config_name!r}"
            if config_name in {c.name for c in configurations}:
                raise fail(where, "named twice, expected unique configuration names")
            grid = table.get("grid", DEFAULT_GRID)
            if grid not in REPORT_GRIDS:
                raise fail(f"{where} grid",
                           f"{grid!r}, expected one of {', '.join(REPORT_GRIDS)}")
            options = {**shared, **self.build_options(table, where, CONFIGURATION_KEYS),
                       **FIXED_KEYS}
            try:
                check_config(BuildConfig(**options))
            except DflogError as error:
                raise fail(where, str(error)) from None
            configurations.append(Configuration(config_name, grid,
                                                tuple(sorted(options.items()))))
        return tuple(configurations)

    def build_options(self, table: object, where: str,
                      other_keys: tuple[str, ...] = ()) -> dict[str, Any]:
        """A table's BuildConfig keyword arguments, checked by name and type as a BUILD.toml's
        are (``check_build_table``); the study fixes ``FIXED_KEYS`` itself."""
        for key in FIXED_KEYS:
            if isinstance(table, dict) and key in table:
                raise self.fail(f"{where} {key}", f"a study scores the final maps ({key} = "
                                                  f"{FIXED_KEYS[key]!r}); remove the key")
        return check_build_table(table, self.source, where, other_keys, DflogError)

    def recordings(self, table: object, folder: Path,
                   ) -> tuple[tuple[str, ...], tuple[str, ...], tuple[int, ...], int,
                              tuple[int, ...]]:
        """[recordings]: files (resolved from ``folder``), rooms, seeds, generated rooms and
        their seeds."""
        fail = self.fail
        recordings = self.check_keys(table, RECORDING_KEYS, "[recordings]")
        files = recordings.get("files", [])
        rooms = recordings.get("rooms", [])
        seeds = recordings.get("seeds", [1])
        for key, value, kind in (("files", files, str), ("rooms", rooms, str),
                                 ("seeds", seeds, int)):
            if not (isinstance(value, list)
                    and all(isinstance(v, kind) and not isinstance(v, bool) for v in value)):
                raise fail(f"[recordings] {key}", f"{value!r}, expected a list of "
                                                  f"{'strings' if kind is str else 'integers'}")
        known_rooms = shipped_environments()
        for room in rooms:
            if room not in known_rooms:
                raise fail("[recordings] rooms", f"unknown room {room!r}, expected one of "
                                                 f"{', '.join(known_rooms)}")
        if rooms and not seeds:
            raise fail("[recordings] seeds", "empty, expected at least one seed for the rooms")
        if len(set(seeds)) != len(seeds):
            raise fail("[recordings] seeds", f"{seeds!r} repeats a seed")
        generated = recordings.get("generated_rooms", 0)
        if isinstance(generated, bool) or not isinstance(generated, int) or generated < 0:
            raise fail("[recordings] generated_rooms",
                       f"{generated!r}, expected an integer >= 0")
        generated_seeds = recordings.get("generated_seeds", [1])
        if not (isinstance(generated_seeds, list) and generated_seeds and all(
                isinstance(v, int) and not isinstance(v, bool) and v >= 0
                for v in generated_seeds)):
            raise fail("[recordings] generated_seeds", f"{generated_seeds!r}, expected a "
                                                       "non-empty list of integers >= 0")
        if len(set(generated_seeds)) != len(generated_seeds):
            raise fail("[recordings] generated_seeds", f"{generated_seeds!r} repeats a seed")
        for seed_value in seeds:
            if seed_value < 0:
                raise fail("[recordings] seeds", f"{seed_value!r}, expected integers >= 0")
        if not files and not rooms and not generated:
            raise fail("[recordings]", "expected files, rooms or generated_rooms to study")
        resolved = tuple(str(folder / f) if not Path(f).is_absolute() else f for f in files)
        return resolved, tuple(rooms), tuple(seeds), generated, tuple(generated_seeds)

    def pairs(self, tables: list[Any], names: set[str],
              ) -> tuple[tuple[tuple[str, str], ...], tuple[tuple[str, str], ...]]:
        """[[pair]]: every declared pair, and the primary ones."""
        fail = self.fail
        pairs: list[tuple[str, str]] = []
        primary: list[tuple[str, str]] = []
        for index, table in enumerate(tables):
            where = f"pair[{index}]"
            self.check_keys(table, PAIR_KEYS, where)
            for key in ("a", "b"):
                if not isinstance(table.get(key), str) or table[key] not in names:
                    raise fail(f"{where} {key}", f"{table.get(key)!r}, expected a "
                                                 f"configuration name: "
                                                 f"{', '.join(sorted(names))}")
            if table["a"] == table["b"]:
                raise fail(where, f"compares {table['a']!r} with itself")
            if (table["a"], table["b"]) in pairs:
                raise fail(where, f"compares {table['a']!r} with {table['b']!r} a second time")
            if not isinstance(table.get("primary", False), bool):
                raise fail(f"{where} primary", f"{table['primary']!r}, expected true or false")
            pairs.append((table["a"], table["b"]))
            if table.get("primary", False):
                primary.append(pairs[-1])
        return tuple(pairs), tuple(primary)


def _evaluation(table: object, check_keys: Any, fail: Any) -> Evaluation:
    """The ``[evaluation]`` table, checked."""
    table = check_keys(table, EVALUATION_KEYS, "[evaluation]")
    defaults = Evaluation()

    def clamp(value: object, where: str) -> tuple[float, float]:
        if not (isinstance(value, list) and len(value) == 2 and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value)
                and 0.0 <= value[0] < 0.5 < value[1] <= 1.0):
            raise fail(where, f"{value!r}, expected [low, high] with 0 <= low < 0.5 < high <= 1")
        return float(value[0]), float(value[1])

    def walls(value: object, where: str) -> str:
        if value not in WALL_CONVENTIONS:
            raise fail(where, f"{value!r}, expected one of {', '.join(WALL_CONVENTIONS)}")
        return str(value)

    alpha = table.get("alpha", defaults.alpha)
    if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not 0.0 < alpha < 1.0:
        raise fail("[evaluation] alpha", f"{alpha!r}, expected a number between 0 and 1")
    margins = check_keys(table.get("margins", {}), metric_names(), "[evaluation] margins")
    for metric, value in margins.items():
        if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
            raise fail(f"[evaluation] margins {metric}", f"{value!r}, expected a number >= 0")
    sweep = check_keys(table.get("sweep", {}), SWEEP_KEYS, "[evaluation] sweep")
    clamps = sweep.get("clamp", [list(c) for c in defaults.sweep_clamps])
    wall_sweep = sweep.get("walls", list(defaults.sweep_walls))
    for key, value in (("clamp", clamps), ("walls", wall_sweep)):
        if not (isinstance(value, list) and value):
            raise fail(f"[evaluation] sweep {key}", f"{value!r}, expected a non-empty list")
    return Evaluation(
        clamp=clamp(table["clamp"], "[evaluation] clamp") if "clamp" in table
        else defaults.clamp,
        walls=walls(table.get("walls", defaults.walls), "[evaluation] walls"),
        alpha=float(alpha),
        margins=tuple(sorted((m, float(v)) for m, v in margins.items())),
        sweep_clamps=tuple(dict.fromkeys(clamp(c, "[evaluation] sweep clamp") for c in clamps)),
        sweep_walls=tuple(dict.fromkeys(walls(w, "[evaluation] sweep walls")
                                        for w in wall_sweep)))
