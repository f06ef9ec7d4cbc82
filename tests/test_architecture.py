"""Data flows one way: recorders -> recording -> analysis. The shared core (`dflog/`) depends on
neither side; only the command line and the benchmarks, which span both, import them."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SPANNING = ("dflog/commands", "dflog/bench")  # may import both sides


def imported_packages(path: Path) -> set[str]:
    """Top-level packages a module imports (absolute imports, at any depth in the module)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def modules(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*.py")
                  if not any(p.is_relative_to(ROOT / s) for s in SPANNING))


@pytest.mark.parametrize(("package", "forbidden"), [
    ("analysis", {"recorders"}),
    ("recorders", {"analysis"}),
    ("dflog", {"analysis", "recorders"}),
])
def test_no_module_imports_against_the_flow(package: str, forbidden: set[str]) -> None:
    offenders = {str(p.relative_to(ROOT)): sorted(imported_packages(p) & forbidden)
                 for p in modules(package)}
    assert modules(package)
    assert {k: v for k, v in offenders.items() if v} == {}


def test_the_checker_sees_imports_inside_functions(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from recorders.sim import world\n    import analysis.lgm\n")
    assert imported_packages(module) == {"recorders", "analysis"}
