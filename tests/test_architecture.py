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


def imported_modules(path: Path, annotations: bool = True) -> set[str]:
    """Project modules a file imports or names in a string, as dotted names; without
    ``annotations``, not those imported under ``if TYPE_CHECKING:`` only."""
    names: set[str] = set()
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if not annotations and isinstance(node, ast.If) and _type_checking(node.test):
            node.body = []  # skipped by the rest of the walk
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and (
                MODULE_STRING.fullmatch(node.value)):
            names.add(node.value)
    resolved = {resolve(n) for n in names if n.split(".")[0] in PROJECT}
    return {n for n in resolved if n is not None}


def _type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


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
    aside): one of the two holds a piece that belongs in a third module both can import.
    Imports for annotations only (``if TYPE_CHECKING:``) do not count: a protocol and the
    class it is given to may name each other's types, as a sensor model and its grid do."""
    graph = {}
    for path in files:
        name = module_name(path)
        graph[name] = {m for m in imported_modules(path, annotations=False)
                       if m != name and not m.startswith(name + ".")
                       and not name.startswith(m + ".")}
    return sorted({tuple(sorted((a, b))) for a, imports in graph.items() for b in imports
                   if a in graph.get(b, set())})


def test_the_cycle_checker_counts_run_time_imports_not_annotations(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch,
                                                                   ) -> None:
    monkeypatch.setattr(f"{__name__}.ROOT", tmp_path)
    monkeypatch.setattr(f"{__name__}.REPO", tmp_path)
    (tmp_path / "analysis").mkdir()
    typed = "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from analysis.{} import X\n"
    files = {"a": typed.format("b"), "b": "from analysis.a import Y\n",
             "c": "def f():\n    from analysis.d import Z\n", "d": "import analysis.c\n"}
    for name, source in files.items():
        (tmp_path / "analysis" / f"{name}.py").write_text(source)
    assert mutual_imports(sorted((tmp_path / "analysis").glob("*.py"))) == [
        ("analysis.c", "analysis.d")]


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


# Another library's private names: what it may change in any release. A name with a leading
# underscore (not a dunder) of a module or object from outside the project is never imported,
# read or set, and no attribute of another library's module or class is replaced.
# Underscore names that their library documents as public:
DOCUMENTED_UNDERSCORE = {"os._exit"}  # exit without cleanup, for a child after fork
NAMEDTUPLE_API = {"_replace", "_asdict", "_fields", "_make", "_field_defaults"}
# Attributes of another library's module that it documents as there to be set:
SETTABLE = {"sys.excepthook", "sys.stdout", "sys.stderr"}


def is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def root_name(node: ast.expr) -> str | None:
    """The name an expression starts from: ``a`` of ``a.b(c)[d].e``."""
    while isinstance(node, ast.Attribute | ast.Call | ast.Subscript):
        node = node.func if isinstance(node, ast.Call) else node.value
    return node.id if isinstance(node, ast.Name) else None


def own_private_names(files: list[Path]) -> set[str]:
    """Every underscore name the project itself defines: functions, classes, attributes set,
    variables, parameters."""
    names: set[str] = set()
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                names.add(node.name)
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                names.add(node.attr)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                names.add(node.id)
            elif isinstance(node, ast.arg):
                names.add(node.arg)
    return {name for name in names if is_private(name)}


def foreign_private_uses(path: Path, own: set[str]) -> list[str]:
    """Where a file touches another library's private names or replaces an attribute of one of
    its modules or classes, as ``line N: what``. An object counts as another library's when its
    name was imported from outside the project, or assigned from an expression that starts from
    such a name; an underscore attribute of anything else counts when the project defines no
    such name (``own``)."""
    tree = ast.parse(path.read_text(), str(path))
    found: list[str] = []
    imported: set[str] = set()  # names bound by an import of another library
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in PROJECT:
                    continue
                if any(map(is_private, alias.name.split("."))):
                    found.append(f"line {node.lineno}: imports {alias.name}")
                imported.add(alias.asname or alias.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and (
                node.module.split(".")[0] not in (*PROJECT, "__future__")):
            for alias in node.names:
                if any(map(is_private, [*node.module.split("."), alias.name])):
                    found.append(f"line {node.lineno}: imports {alias.name} from {node.module}")
                imported.add(alias.asname or alias.name)
    bindings = [(target.id, node.value) for node in ast.walk(tree)
                if isinstance(node, ast.Assign | ast.AnnAssign | ast.NamedExpr) and node.value
                for target in (node.targets if isinstance(node, ast.Assign) else [node.target])
                if isinstance(target, ast.Name)]
    bindings += [(item.optional_vars.id, item.context_expr) for node in ast.walk(tree)
                 if isinstance(node, ast.With | ast.AsyncWith) for item in node.items
                 if isinstance(item.optional_vars, ast.Name)]
    foreign = set(imported)
    while new := {name for name, value in bindings
                  if name not in foreign and root_name(value) in foreign}:
        foreign |= new
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and is_private(node.attr):
            base = root_name(node.value)
            if ast.unparse(node) in DOCUMENTED_UNDERSCORE or node.attr in NAMEDTUPLE_API:
                continue
            if base in foreign or (base not in ("self", "cls") and node.attr not in own):
                found.append(f"line {node.lineno}: touches {ast.unparse(node)}")
        targets = (node.targets if isinstance(node, ast.Assign)
                   else [node.target] if isinstance(node, ast.AugAssign | ast.AnnAssign) else [])
        found += [f"line {node.lineno}: replaces {ast.unparse(target)}" for target in targets
                  if isinstance(target, ast.Attribute) and isinstance(target.value, ast.Name
                                                                      | ast.Attribute)
                  and _dotted_root(target.value) in imported
                  and ast.unparse(target) not in SETTABLE]
    return sorted(set(found))


def _dotted_root(node: ast.expr) -> str | None:
    """The first name of a plain dotted name (``a`` of ``a.b.c``), else None."""
    while isinstance(node, ast.Attribute):
        node = node.value
    return node.id if isinstance(node, ast.Name) else None


def test_no_module_touches_another_librarys_private_names() -> None:
    files = project_files()
    own = own_private_names(files)
    found = {str(p.relative_to(ROOT)): uses for p in files
             if (uses := foreign_private_uses(p, own))}
    assert found == {}


@pytest.mark.parametrize(("source", "offence"), [
    ("import mcap.writer\nmcap.writer.zstandard = None\n",
     "line 2: replaces mcap.writer.zstandard"),
    ("from mcap import writer\nwriter.zstandard = None\n", "line 2: replaces writer.zstandard"),
    ("from mcap.reader import SeekingReader\n\ndef f(file, summary):\n"
     "    reader = SeekingReader(file)\n    reader._summary = summary\n",
     "line 5: touches reader._summary"),
    ("def f(frame):\n    return frame._df\n", "line 2: touches frame._df"),
    ("import numba\nnumba.core._cache\n", "line 2: touches numba.core._cache"),
    ("from polars._utils import parse\n", "line 1: imports parse from polars._utils"),
    ("from rerun import _send\n", "line 1: imports _send from rerun"),
    ("import rosbags._internal\n", "line 1: imports rosbags._internal"),
])
def test_the_checker_catches_each_kind_of_reach_into_a_library(tmp_path: Path, source: str,
                                                                 offence: str) -> None:
    path = tmp_path / "m.py"
    path.write_text(source)
    assert offence in foreign_private_uses(path, own={"_summary"})


def test_the_checker_lets_a_module_use_its_own_private_names(tmp_path: Path) -> None:
    path = tmp_path / "m.py"
    path.write_text("import os\n\nclass A:\n    def __init__(self):\n        self._x = 1\n\n"
                    "    def same(self, other):\n        return self._x == other._x\n\n"
                    "def f(point):\n    os._exit(point._replace(x=1).__class__)\n")
    assert foreign_private_uses(path, own={"_x"}) == []


LAZY_PACKAGES = ("analysis", "analysis.rebuild", "analysis.view")


def type_checking_names(path: Path) -> dict[str, str]:
    """name -> module of the imports under ``if TYPE_CHECKING:`` in a file."""
    names: dict[str, str] = {}
    for node in ast.parse(path.read_text(), str(path)).body:
        if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING":
            names |= {alias.asname or alias.name: statement.module for statement in node.body
                      if isinstance(statement, ast.ImportFrom) and statement.module
                      for alias in statement.names}
    return names


@pytest.mark.parametrize("package", LAZY_PACKAGES)
def test_type_checkers_see_every_lazy_name_from_its_home(package: str) -> None:
    # the names a package hands out on first use (its _HOMES) are the names type checkers and
    # editors import under TYPE_CHECKING, each from the same module
    import importlib

    homes = importlib.import_module(package)._HOMES
    init = REPO.joinpath(*package.split(".")) / "__init__.py"
    assert type_checking_names(init) == homes


def test_every_package_says_it_is_typed() -> None:
    assert all((REPO / package / "py.typed").is_file() for package in PROJECT)
