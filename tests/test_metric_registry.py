"""A new metric is one function and one registration (analysis/metrics.py, ``register``): a
toy metric, registered here, is computed for every grid and reported by `dflog score` beside
the shipped ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis import metrics
from analysis.metrics import METRIC_NAMES, Metric, MetricInputs, blueprint_metrics, register
from dflog.app.cli import main
from dflog.world.blueprint import OCCUPIED, load_blueprint, save_map_server
from dflog.world.environments import RECORDINGS


def occupied_share(inputs: MetricInputs) -> dict[str, float]:
    """The toy metric: the share of the blueprint's known cells the map calls occupied."""
    region = inputs.truth >= 0
    return {"occupied_share": float(np.mean(inputs.prob[region] > 0.5))}


@pytest.fixture
def toy_metric(monkeypatch: pytest.MonkeyPatch) -> Metric:
    monkeypatch.setattr(metrics, "METRICS", list(metrics.METRICS))  # restored after the test
    return register(Metric({"occupied_share": 0}, occupied_share))


def test_a_registered_metric_is_computed_beside_the_shipped_ones(toy_metric: Metric) -> None:
    truth = np.array([[0, 0, 100, -1]], np.int8)
    prob = np.array([[0.2, 0.9, 0.9, 0.9]])
    values = blueprint_metrics(prob, np.ones_like(prob, bool), truth, 0.05)
    assert list(values) == [*METRIC_NAMES, "occupied_share"]
    assert values["occupied_share"] == pytest.approx(2 / 3)  # the unknown cell is not counted
    assert metrics.metric_sense()["occupied_share"] == 0
    with pytest.raises(ValueError, match="'occupied_share' is registered already"):
        register(Metric({"occupied_share": 1}, occupied_share))


def test_dflog_score_reports_a_registered_metric(toy_metric: Metric, tmp_path: Path) -> None:
    raster = load_blueprint(RECORDINGS / "env1" / "blueprint.toml").rasterise()
    blueprint_yaml = tmp_path / "bp.yaml"
    save_map_server(raster, blueprint_yaml)
    out = tmp_path / "s.md"
    assert main(["score", str(blueprint_yaml), "--blueprint", str(blueprint_yaml),
                 "--out", str(out)]) == 0
    known = raster.data >= 0
    share = float(np.mean(raster.data[known] == OCCUPIED))
    assert f"| occupied_share | {share:.4g} |" in out.read_text()


def test_the_shipped_metrics_keep_their_order_and_senses() -> None:
    assert METRIC_NAMES[:3] == ("boundary_precision_k0", "boundary_recall_k0", "boundary_f_k0")
    assert METRIC_NAMES[-1] == "unknown_fraction" and len(METRIC_NAMES) == 31
    assert metrics.METRIC_SENSE["brier_clamped"] == -1 and metrics.METRIC_SENSE["f1"] == 1
