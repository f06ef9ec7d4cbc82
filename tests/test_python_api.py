"""The five notebook lines of docs/python-api.md, run as written, as a notebook cell runs them:
the block's last line is the cell's value, a figure whose axes are the grid's metric extent."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path
from typing import Any

import matplotlib
import polars as pl
import pytest

REPO = Path(__file__).resolve().parents[1]


def notebook_lines() -> str:
    doc = (REPO / "docs" / "python-api.md").read_text()
    section = doc.split("## Five lines in a notebook", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def run_cell(code: str, namespace: dict[str, Any]) -> Any:
    """Run ``code`` as a notebook cell: every statement, the last one's value returned when it
    is an expression."""
    tree = ast.parse(code, "docs/python-api.md")
    last = tree.body.pop() if tree.body and isinstance(tree.body[-1], ast.Expr) else None
    exec(compile(tree, "docs/python-api.md", "exec"), namespace)
    if last is None:
        return None
    return eval(compile(ast.Expression(last.value), "docs/python-api.md", "eval"), namespace)


def test_the_five_notebook_lines_plot_a_grid_on_its_metric_extent(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.figure import Figure

    matplotlib.use("Agg")
    code = notebook_lines()
    assert len(code.strip().splitlines()) == 5
    monkeypatch.chdir(REPO)  # the block opens a shipped recording by its path in the repository
    namespace: dict[str, Any] = {}
    figure = run_cell(code, namespace)
    assert isinstance(figure, Figure)
    grid = namespace["grid"]
    f = grid.frame
    assert grid.extent == (f.origin_x, f.origin_x + f.width * f.resolution, f.origin_y,
                           f.origin_y + f.height * f.resolution)
    ax = figure.axes[0]
    assert (*ax.get_xlim(), *ax.get_ylim()) == pytest.approx(grid.extent)
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (m)", "y (m)")
    # the blueprint's walls are drawn over the map, and the poses line is a polars frame
    assert ax.collections, "no wall outline"
    poses = namespace["rec"].poses()
    assert isinstance(poses, pl.DataFrame) and {"x", "y", "theta"} <= set(poses.columns)
    assert poses.height > 0


def test_importing_build_maps_loads_no_kernel_until_it_is_called() -> None:
    probe = ("import sys\n"
             "from analysis import build_maps, grid_figure, open_recording\n"
             "heavy = ('numba', 'polars', 'scipy', 'numpy', 'matplotlib')\n"
             "print(sorted(m for m in heavy if m in sys.modules))\n"
             "import inspect\n"
             "print(list(inspect.signature(build_maps).parameters)[:3])\n"
             "print('analysis.rebuild.result' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True,
                         text=True, cwd=REPO).stdout.splitlines()
    # nothing heavy at the import; the signature is the function's own, and asking for it
    # imports the build
    assert out == ["[]", "['recording', 'config', 'out_dir']", "True"]


def test_the_api_benchmark_times_the_import_as_fresh_processes(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from dflog.app.bench import api as bench
    from dflog.app.commands.bench import SUITES

    assert SUITES["api"] == "dflog.app.bench.api"
    runs: list[list[str]] = []

    def fake_run(argv: list[str], **kwargs: Any) -> None:
        runs.append(argv)

    monkeypatch.setattr(bench.subprocess, "run", fake_run)
    figures = bench.run(quick=False)
    assert set(figures) == {"python_startup_seconds", "python_import_build_maps_seconds",
                            "python_import_build_modules_seconds"}
    # five fresh interpreters for each figure, the median kept
    assert runs == [[sys.executable, "-c", code] for code in
                    ["pass"] * 5 + ["from analysis import build_maps"] * 5
                    + ["import analysis.rebuild.result"] * 5]
