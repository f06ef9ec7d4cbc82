"""The house: data flows recorders -> recording -> analysis, and dflog's floors stack
world < recording < app. Every import counts, at any depth of a module (lazy imports inside
functions too), and so does a module named in a string (``importlib`` targets, ``-m`` children).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]  # where module names are resolved
ROOT = REPO  # where the checked files lie (a test points it elsewhere)
PROJECT = ("dflog", "recorders", "analysis")
MODULE_STRING = re.compile(r"(?:dflog|recorders|analysis)(?:\.[a-z_][a-z0-9_]*)+")

# room -> the rooms it may import (besides itself). dflog.errors, dflog.signals and the dflog
# package root (its __version__) are the ground every room stands on.
GROUND = {"dflog", "dflog.errors", "dflog.signals"}
ALLOWED = {
    "dflog.world": GROUND,
    "dflog.recording": GROUND | {"dflog.world"},
    "recorders": GROUND | {"dflog.world", "dflog.recording"},
    "analysis": GROUND | {"dflog.world", "dflog.recording"},
    "dflog.app": GROUND | {"dflog.world", "dflog.recording", "recorders", "analysis"},
}


def room_of(module: str) -> str:
    """The room a dotted module name belongs to."""
    for room in sorted(ALLOWED, key=len, reverse=True):
        if module == room or module.startswith(room + "."):
            return room
    return module


def resolve(name: str) -> str | None:
    """The longest prefix of a dotted name that is a project module or package, else None (a
    string such as the metadata name "dflog.rig" is no module)."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        base = REPO.joinpath(*parts[:end])
        if base.with_suffix(".py").is_file() or (base / "__init__.py").is_file():
            return ".".join(parts[:end])
    return None


def imported_modules(path: Path) -> set[str]:
    """Project modules a file imports or names in a string, as dotted names."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and (
                MODULE_STRING.fullmatch(node.value)):
            names.add(node.value)
    resolved = {resolve(n) for n in names if n.split(".")[0] in PROJECT}
    return {n for n in resolved if n is not None}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_files() -> list[Path]:
    return sorted(p for package in PROJECT for p in (ROOT / package).rglob("*.py"))


def violations(files: list[Path]) -> dict[str, list[str]]:
    found: dict[str, list[str]] = {}
    for path in files:
        room = room_of(module_name(path))
        if room not in ALLOWED:  # dflog/__init__.py, dflog/errors.py: the ground itself
            bad = sorted(m for m in imported_modules(path) if m.split(".")[0] in PROJECT
                         and room_of(m) not in GROUND and not m.startswith("dflog.errors"))
        else:
            bad = sorted(m for m in imported_modules(path)
                         if room_of(m) != room and room_of(m) not in ALLOWED[room]
                         and m not in GROUND and not m.startswith("dflog.errors"))
        if bad:
            found[str(path.relative_to(ROOT))] = bad
    return found


def test_every_module_lives_in_a_room() -> None:
    rooms = {room_of(module_name(p)) for p in project_files()}
    assert rooms - set(ALLOWED) <= GROUND


def test_no_import_runs_back_up_a_floor_or_across_the_flow() -> None:
    assert len(project_files()) > 80
    assert violations(project_files()) == {}


@pytest.mark.parametrize(("where", "source", "offender"), [
    ("analysis/m.py", "def f():\n    from recorders.sim import world\n", "recorders.sim.world"),
    ("recorders/m.py", "import analysis.lgm\n", "analysis.lgm"),
    ("dflog/world/m.py", "from dflog.recording.messages import Log\n",
     "dflog.recording.messages"),
    ("dflog/recording/m.py", "import importlib\nimportlib.import_module('dflog.app.cli')\n",
     "dflog.app.cli"),
    ("analysis/m.py", "from dflog.app.commands import options\n", "dflog.app.commands.options"),
])
def test_the_checker_catches_each_kind_of_upward_import(tmp_path: Path, where: str, source: str,
                                                        offender: str,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(f"{__name__}.ROOT", tmp_path)
    path = tmp_path / where
    path.parent.mkdir(parents=True)
    path.write_text(source)
    assert offender in violations([path])[where]


def mutual_imports(files: list[Path]) -> list[tuple[str, str]]:
    """Pairs of project modules that import each other (a package and its own submodules
    aside): one of the two holds a piece that belongs in a third module both can import."""
    graph = {}
    for path in files:
        name = module_name(path)
        graph[name] = {m for m in imported_modules(path)
                       if m != name and not m.startswith(name + ".")
                       and not name.startswith(m + ".")}
    return sorted({tuple(sorted((a, b))) for a, imports in graph.items() for b in imports
                   if a in graph.get(b, set())})


def test_no_two_modules_import_each_other() -> None:
    assert mutual_imports(project_files()) == []


def test_the_checker_catches_two_modules_importing_each_other(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(f"{__name__}.ROOT", tmp_path)
    monkeypatch.setattr(f"{__name__}.REPO", tmp_path)
    (tmp_path / "analysis").mkdir()
    (tmp_path / "analysis" / "__init__.py").write_text("")
    (tmp_path / "analysis" / "batch.py").write_text("from analysis.cluster import run\n")
    (tmp_path / "analysis" / "cluster.py").write_text(
        "def run():\n    from analysis.batch import job\n")
    files = sorted((tmp_path / "analysis").glob("*.py"))
    assert mutual_imports(files) == [("analysis.batch", "analysis.cluster")]
