"""docs/python-api.md against the code: every signature it writes out (``name(a, b=None)``)
lists the parameters the function or class has, in order, and every call in its Python blocks
passes only keywords the callee takes, so a parameter added, renamed or removed fails here
until the page says so."""

from __future__ import annotations

import ast
import inspect
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import analysis
import analysis.figures
import analysis.lgm
import analysis.sensor_model
from analysis.rebuild.config_file import load_build_config
from recorders.sim.session import simulate

DOC = Path(__file__).resolve().parents[1] / "docs" / "python-api.md"
PUBLIC: dict[str, Callable[..., Any]] = {
    "build_maps": analysis.build_maps, "iter_build": analysis.iter_build,
    "open_recording": analysis.open_recording, "BuildConfig": analysis.BuildConfig,
    "ProbabilityGrid": analysis.ProbabilityGrid, "Snapshot": analysis.Snapshot,
    "grid_figure": analysis.figures.grid_figure, "map_panel": analysis.figures.map_panel,
    "paired_plot": analysis.figures.paired_plot, "block_means": analysis.figures.block_means,
    "save_figure": analysis.figures.save_figure, "load_build_config": load_build_config,
    "simulate": simulate, "register_model": analysis.sensor_model.register_model,
    "ModelKind": analysis.sensor_model.ModelKind, "SensorSetup": analysis.sensor_model.SensorSetup,
    "add_likelihoods": analysis.lgm.LogOddsGrid.add_likelihoods,
}
# `name(a, b=1, c="x")` in running text: a signature as the page writes it
SIGNATURE = re.compile(r"`(\w+)\(((?:\w+(?:=[^,()`]*)?(?:, )?)*)\)(?: -> [^`]+)?`")


def parameters(function: Callable[..., Any]) -> list[str]:
    return [p for p in inspect.signature(function).parameters if p != "self"]


def written_signatures() -> list[tuple[str, list[str]]]:
    return [(name, [p.split("=")[0] for p in params.split(", ")])
            for name, params in SIGNATURE.findall(DOC.read_text()) if name in PUBLIC and params]


def test_the_page_writes_out_the_main_signatures() -> None:
    assert {"build_maps", "iter_build", "grid_figure", "ProbabilityGrid", "Snapshot"} <= {
        name for name, _ in written_signatures()}


@pytest.mark.parametrize(("name", "written"), written_signatures())
def test_each_written_signature_lists_the_parameters_in_order(name: str,
                                                              written: list[str]) -> None:
    assert written == parameters(PUBLIC[name])


def test_each_call_in_the_code_blocks_passes_keywords_the_callee_takes() -> None:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    calls = [node for block in blocks for node in ast.walk(ast.parse(block))
             if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
             and node.func.id in PUBLIC]
    assert len(calls) > 8
    unknown = [(call.func.id, keyword.arg) for call in calls for keyword in call.keywords
               if keyword.arg not in parameters(PUBLIC[call.func.id])]
    assert unknown == []
