# mypy: disallow-any-expr
"""The Python API as a notebook uses it, for the type checker only (``.ci/run``: mypy; never
run). Every name comes through the packages' lazy exports; each call's type is asserted, and
no other expression may be of type ``Any`` (the line above), so a name the checker cannot see
through ``__getattr__`` fails it, and so does a call that no longer fits the signatures
docs/python-api.md shows."""

from __future__ import annotations

from pathlib import Path
from typing import assert_type

from analysis import (
    BuildConfig,
    BuildReport,
    BuildResult,
    MapBuild,
    ProbabilityGrid,
    Snapshot,
    build_maps,
    iter_build,
    open_recording,
)
from analysis.rebuild import BuildPlan, plan_build
from analysis.sensor_model import (
    ConeModel,
    LaserModel,
    ModelKind,
    SensorModel,
    SensorSetup,
    cone_from_config,
    model_kind,
    model_names,
    register_model,
)
from analysis.view import DEFAULT_PERIOD_S, ViewReport, write_view
from dflog.recording.reader import ChannelInfo, Recording


def notebook(path: Path) -> None:
    """The calls of docs/python-api.md, with the types they give."""
    rec = assert_type(open_recording(path), Recording)
    assert_type(rec.channels, dict[str, ChannelInfo])
    config = assert_type(BuildConfig(resolution=0.05, fusion="bayes-trust"), BuildConfig)
    result = assert_type(build_maps(rec, config, out_dir=path.parent / "maps", force=True),
                         BuildResult)
    fused = assert_type(result.grids["fused"], ProbabilityGrid)
    assert_type(fused.extent, tuple[float, float, float, float])
    assert_type(result.match, dict[str, float])
    assert_type(result.baseline_match, dict[str, float])
    assert_type(result.report, BuildReport)
    build = assert_type(iter_build(path, BuildConfig(snapshot=5.0)), MapBuild)
    for snapshot in build:
        assert_type(snapshot, Snapshot)
        assert_type(snapshot.step, int)
    assert_type(plan_build(rec, config), BuildPlan)
    assert_type(write_view(path, path.with_suffix(".rrd"), force=True), ViewReport)
    assert_type(DEFAULT_PERIOD_S, float)


def sensor_models(config: BuildConfig) -> None:
    """The shipped models satisfy the protocol every registered model follows."""
    setup = SensorSetup("sonar_0", 6.45, half_angle=0.26)
    cone: SensorModel = assert_type(cone_from_config(config, setup), ConeModel)
    beam: SensorModel = LaserModel.for_scan(0.006, 5.6, 0.03)
    kind = assert_type(model_kind("sonar", config.sonar_model), ModelKind)
    assert_type(kind.make(config, setup), SensorModel)
    assert_type(register_model(kind), ModelKind)
    assert_type(model_names("laser"), tuple[str, ...])
    assert_type((cone.max_range, beam.half_angle), tuple[float, float])
