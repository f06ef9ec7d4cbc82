"""A sensor model is one class and one registration (``analysis.sensor_model.register_model``):
every registered model is held to its own literal oracle, and a toy sonar model registered here
maps a shipped room through ``build_maps`` and ``dflog build --config`` without any other
change."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from analysis import sensor_model
from analysis.lgm import LogOddsGrid, logit
from analysis.literal import bayes_update
from analysis.rebuild import BuildConfig, build_maps
from analysis.sensor_model import (
    MODELS,
    ModelKind,
    Scan,
    SensorSetup,
    model_kind,
    model_names,
    register_model,
)
from dflog.app.cli import main
from dflog.errors import ConfigError, DflogError
from dflog.world.blueprint import GridFrame
from dflog.world.environments import RECORDINGS

FRAME = GridFrame(-1.0, -0.5, 0.1, 36, 30)  # 3.6 m x 3.0 m, 10 cm cells
CONFIG = BuildConfig(resolution=0.1)
SETUP = SensorSetup("sensor", 2.5, half_angle=math.radians(15), angle_increment=math.radians(4))
P_HIT = 0.7


@dataclass(frozen=True)
class EndPointModel:
    """The toy: a sonar reading says only that the cell holding its end point is occupied,
    P(s|O) = ``P_HIT``; a no echo or an invalid reading touches nothing."""

    max_range: float
    half_angle: float

    def _cell(self, frame: GridFrame, x: float, y: float, yaw: float,
              s: float) -> tuple[int, int] | None:
        if not 0.0 <= s < self.max_range:
            return None
        col = math.floor((x + s * math.cos(yaw) - frame.origin_x) / frame.resolution)
        row = math.floor((y + s * math.sin(yaw) - frame.origin_y) / frame.resolution)
        return (row, col) if 0 <= row < frame.height and 0 <= col < frame.width else None

    def update(self, grid: LogOddsGrid, x: float, y: float, yaw: float, reading: float) -> None:
        cell = self._cell(grid.frame, x, y, yaw, reading)
        if cell is not None:
            grid.add_likelihoods(np.array([cell[0]]), np.array([cell[1]]), np.array([P_HIT]))

    def literal_update(self, prob: list[list[float]], frame: GridFrame, x: float, y: float,
                       yaw: float, reading: float) -> None:
        cell = self._cell(frame, x, y, yaw, reading)
        if cell is not None:
            prob[cell[0]][cell[1]] = bayes_update(prob[cell[0]][cell[1]], P_HIT)

    def reach(self, ranges: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return np.where((ranges >= 0.0) & (ranges < self.max_range), ranges, 0.0)


def end_point_model(config: BuildConfig, setup: SensorSetup) -> EndPointModel:
    return EndPointModel(setup.max_range, setup.half_angle or 0.1)


@pytest.fixture
def toy_model(monkeypatch: pytest.MonkeyPatch) -> ModelKind:
    monkeypatch.setattr(sensor_model, "MODELS", dict(MODELS))  # restored after the test
    return register_model(ModelKind("end-point", "sonar", end_point_model,
                                    "the cell at the end point only"))


def readings(sensor: str, rng: np.random.Generator) -> list[tuple[float, float, float, object]]:
    """Random sensor poses in FRAME with a reading each: ranges with invalid, no-echo and
    beyond-range ones among them."""
    angles = (np.arange(31) - 15) * SETUP.angle_increment
    out = []
    for _ in range(12):
        x, y, yaw = rng.uniform(-0.5, 2.3), rng.uniform(0.0, 2.0), rng.uniform(-math.pi, math.pi)
        ranges = rng.uniform(0.2, 2.4, angles.size)
        ranges[rng.random(angles.size) < 0.1] = math.nan
        ranges[rng.random(angles.size) < 0.1] = math.inf
        ranges[rng.random(angles.size) < 0.05] = 3.0
        out.append((x, y, yaw, Scan(angles, ranges) if sensor == "laser" else float(ranges[0])))
    return out


def held_to_its_oracle(kind: ModelKind) -> int:
    """The model's ``update`` on a LogOddsGrid against its ``literal_update``; touched cells."""
    model = kind.make(CONFIG, SETUP)
    grid = LogOddsGrid(FRAME)
    literal = [[0.5] * FRAME.width for _ in range(FRAME.height)]
    for x, y, yaw, reading in readings(kind.sensor, np.random.default_rng(7)):
        grid.add_reading(model, x, y, yaw, reading)
        model.literal_update(literal, FRAME, x, y, yaw, reading)
    np.testing.assert_allclose(grid.probability(), np.array(literal), rtol=0, atol=1e-9)
    return int(grid.known().sum())


@pytest.mark.parametrize("key", list(MODELS), ids="-".join)
def test_every_shipped_model_equals_its_literal_oracle(key: tuple[str, str]) -> None:
    assert held_to_its_oracle(MODELS[key]) > 50


def test_a_registered_model_is_held_to_its_oracle_and_named_in_refusals(
        toy_model: ModelKind) -> None:
    assert 0 < held_to_its_oracle(toy_model) <= 12
    assert model_names("sonar") == ("cone", "end-point") and model_names("laser") == ("beam",)
    assert model_kind("sonar", "end-point") is toy_model
    with pytest.raises(ConfigError, match=r"sonar_model 'point', expected one of cone, "
                                          r"end-point$"):
        model_kind("sonar", "point")
    with pytest.raises(ValueError, match="'end-point' of the sonar is registered already"):
        register_model(toy_model)
    with pytest.raises(DflogError, match="sensor 'radar', expected one of sonar, laser"):
        register_model(ModelKind("x", "radar", end_point_model, ""))


def test_a_registered_model_maps_a_shipped_room(toy_model: ModelKind, tmp_path: Path) -> None:
    recording = RECORDINGS / "env1" / "env1.mcap"
    default = build_maps(recording, BuildConfig(snapshot="end"))
    toy = build_maps(recording, BuildConfig(snapshot="end", sonar_model="end-point"))
    mapped = toy.report.counts["sonar"]["echo"]  # a no echo touches nothing here
    assert mapped == default.report.counts["sonar"]["echo"] > 100
    known = toy.grids["sonar"].known
    assert 0 < known.sum() <= mapped < default.grids["sonar"].known.sum()
    # a cell hit k times holds k * logit(P_HIT): P = 1 / (1 + ((1 - P) / P) ** k)
    hits = np.round(logit_of(toy.grids["sonar"].prob[known]) / logit(P_HIT))
    assert hits.min() >= 1 and hits.sum() <= mapped
    np.testing.assert_allclose(logit_of(toy.grids["sonar"].prob[known]), hits * logit(P_HIT),
                               atol=1e-9)
    np.testing.assert_array_equal(toy.grids["laser"].prob, default.grids["laser"].prob)

    config = tmp_path / "build.toml"
    config.write_text('sonar_model = "end-point"\nsnapshot = "end"\n')
    assert main(["build", str(recording), "--config", str(config),
                 "--out", str(tmp_path / "out")]) == 0
    config.write_text('sonar_model = "point"\n')
    assert main(["build", str(recording), "--config", str(config),
                 "--out", str(tmp_path / "refused")]) == ConfigError.exit_code


def logit_of(prob: np.ndarray) -> np.ndarray:
    return np.log(prob / (1.0 - prob))


def test_likelihoods_from_numpy_are_eq8_in_log_odds_clamped_and_checked() -> None:
    grid = LogOddsGrid(FRAME, clamp=(0.05, 0.97))
    rows, cols = np.array([0, 0, 29]), np.array([0, 1, 35])
    for _ in range(3):
        grid.add_likelihoods(rows, cols, np.array([0.9, 0.3, 0.6]))
    assert grid.logodds[0, 0] == pytest.approx(logit(0.97))  # 3 logit(0.9) = 6.59, clamped
    assert grid.logodds[0, 1] == pytest.approx(3 * logit(0.3))  # -2.54, above logit(0.05)
    assert grid.logodds[29, 35] == pytest.approx(3 * logit(0.6))
    assert grid.updates.sum() == 9 and grid.known().sum() == 3
    for bad, why in (((rows, cols, np.array([0.5, 1.0, 0.5])), "in \\(0, 1\\)"),
                     ((np.array([0, 0]), np.array([2, 2]), np.array([0.6, 0.6])), "twice"),
                     ((np.array([30]), np.array([0]), np.array([0.6])), "outside"),
                     ((rows, cols[:2], np.array([0.6, 0.6])), "one length")):
        with pytest.raises(DflogError, match=why):
            grid.add_likelihoods(*bad)
    assert grid.updates.sum() == 9  # a refused call touches nothing
