"""dflog installed from its wheel works away from the repository: ``uv build``, the wheel into a
fresh environment, and the commands run from an empty folder find the shipped rooms, rigs and
presets inside the installed package.

The fresh environment gets the lockfile's packages from uv's cache (``--offline``: ``uv sync``
has put them there), then the wheel, whose own dependencies must be satisfied by them. Where
that is impossible (no uv, an empty cache) the test skips with the reason; ``.ci/run`` sets
DFLOG_REQUIRE_WHEEL=1, which makes it a failure, after a retry with the network.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from support.components import require

from dflog.world.environments import RECORDINGS, shipped_environments

REPOSITORY = Path(__file__).resolve().parents[1]
REQUIRED = "DFLOG_REQUIRE_WHEEL"
PACKAGES = ("dflog", "analysis", "recorders")
GRIDS = ("sonar", "laser", "conventional", "df_sonar", "df_laser", "fused")


def test_the_wheel_lists_every_shipped_blueprint_where_the_package_looks() -> None:
    """The wheel's allow-list of recordings/ (pyproject.toml) names every environment's
    blueprint and the study spec, and places them where dflog.world.environments looks in an
    installed package: an environment added without listing it would be missing when installed."""
    wheel = tomllib.loads((REPOSITORY / "pyproject.toml").read_text(encoding="utf-8"))[
        "tool"]["hatch"]["build"]["targets"]["wheel"]
    listed = {path for path in wheel["only-include"] if path.startswith("recordings/")}
    assert listed == {"recordings/paper-study.toml"} | {
        f"recordings/{name}/blueprint.toml" for name in shipped_environments()}
    assert RECORDINGS == REPOSITORY / "recordings"  # a checkout reads the folder itself
    assert wheel["sources"] == {"recordings": "dflog/world/recordings"}


@dataclass(frozen=True)
class Installed:
    """A fresh environment holding only the built wheel and its dependencies."""

    bin: Path  # its scripts folder: dflog, python
    site: Path  # its site-packages
    wheel: Path

    def run(self, *args: str, cwd: Path) -> str:
        """``dflog ARGS`` from ``cwd`` with only this environment on the path; its output."""
        env = {key: value for key, value in os.environ.items()
               if key not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME")}
        env["PATH"] = f"{self.bin}{os.pathsep}{env.get('PATH', '')}"
        done = subprocess.run([str(self.bin / "dflog"), *args], cwd=cwd, env=env,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, f"dflog {' '.join(args)}:\n{done.stdout}\n{done.stderr}"
        return done.stdout


def _uv(uv: str, *args: str, cwd: Path = REPOSITORY) -> None:
    """Run ``uv ARGS --offline``; when that fails, retry with the network where the wheel test
    is required (CI has a network), else skip with uv's last line of complaint."""
    offline = subprocess.run([uv, *args, "--offline"], cwd=cwd, capture_output=True, text=True,
                             timeout=300)
    if offline.returncode == 0:
        return
    lines = offline.stderr.strip().splitlines() or ["(no message)"]
    reason = next((line for line in lines if "error" in line), lines[-1])
    if os.environ.get(REQUIRED) == "1":
        online = subprocess.run([uv, *args], cwd=cwd, capture_output=True, text=True,
                                timeout=600)
        assert online.returncode == 0, f"uv {' '.join(args)}:\n{online.stderr}"
        return
    require(False, f"cannot run uv {args[0]} offline ({reason})", REQUIRED)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    """``uv build`` (the sdist, then the wheel from it, as a user gets it), installed into a new
    environment outside the repository."""
    uv = os.environ.get("UV") or shutil.which("uv") or ""  # uv run names itself in UV
    require(bool(uv), "needs uv to build and install the wheel", REQUIRED)
    folder = tmp_path_factory.mktemp("wheel")
    _uv(uv, "build", "--quiet", "--out-dir", str(folder / "dist"))
    wheel = next((folder / "dist").glob("dflog-*.whl"))
    venv = folder / "venv"
    subprocess.run([uv, "venv", "--quiet", "--python", sys.executable, str(venv)], check=True,
                   capture_output=True, timeout=120)
    python = venv / ("Scripts" if os.name == "nt" else "bin") / "python"
    lock = folder / "pylock.toml"
    subprocess.run([uv, "export", "--quiet", "--format", "pylock.toml", "--frozen", "--no-dev",
                    "--no-emit-project", "--output-file", str(lock)], cwd=REPOSITORY,
                   check=True, capture_output=True, timeout=120)
    _uv(uv, "pip", "install", "--quiet", "--python", str(python), "-r", str(lock))
    _uv(uv, "pip", "install", "--quiet", "--python", str(python), str(wheel))
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], check=True, capture_output=True, text=True,
                          timeout=60).stdout.strip()
    return Installed(python.parent, Path(site), wheel)


def _package_files(site: Path) -> set[Path]:
    """The installed packages' files, bytecode and numba's kernel cache (``__pycache__``) aside."""
    return {path for package in PACKAGES for path in (site / package).rglob("*")
            if "__pycache__" not in path.parts}


@pytest.mark.slow  # about a minute: a build (the kernels compiled ahead of time), an install
def test_the_installed_wheel_runs_the_demo_and_the_commands_from_an_empty_folder(
        installed: Installed, tmp_path: Path) -> None:
    assert installed.wheel.stat().st_size < 1_000_000  # the sample recordings stay out
    code = ("import dflog, dflog.world.environments as e; "
            "print(dflog.__file__); print(e.PACKAGED); print(','.join(e.shipped_environments()))")
    where, packaged, rooms = subprocess.run(
        [str(installed.bin / "python"), "-c", code], cwd=tmp_path, capture_output=True,
        text=True, check=True, timeout=60).stdout.split()
    assert Path(where).is_relative_to(installed.site)  # not the checkout's dflog
    assert packaged == "True"
    assert rooms.split(",") == shipped_environments()
    # the wheel's build compiled the kernels ahead of time where it could (a C compiler)
    kind = subprocess.run([str(installed.bin / "python"), "-c", "from analysis.kernel_loader "
                           "import KIND; print(KIND)"], cwd=tmp_path, capture_output=True,
                          text=True, check=True, timeout=60).stdout.strip()
    assert kind in (("aot",) if os.environ.get("DFLOG_REQUIRE_AOT") == "1" else ("aot", "jit"))
    before = _package_files(installed.site)

    text = installed.run("demo", cwd=tmp_path)
    demo = tmp_path / "dflog-demo"
    assert (demo / "env1.mcap").stat().st_size > 100_000
    for grid in GRIDS:
        assert np.load(demo / "maps" / f"{grid}.prob.npy").shape == (140, 160)
        assert f"\n{grid} " in text  # its MATCH line
    assert (demo / "env1.rrd").stat().st_size > 100_000
    assert "P1" in text and "P4" in text  # Table 1 from the packaged blueprint's blocks
    assert f"dflog view {Path('dflog-demo') / 'env1.mcap'} --spawn" in text
    assert "uv run" not in text  # no checkout here to run in

    installed.run("simulate", "env1", "--out", "tour.mcap", "--duration", "20", cwd=tmp_path)
    info = installed.run("info", "tour.mcap", cwd=tmp_path)
    for channel in ("/scan", "/sonar/", "/pose", "/tf_static"):
        assert channel in info
    installed.run("build", "tour.mcap", "--out", "maps", cwd=tmp_path)
    for grid in GRIDS:
        assert np.load(tmp_path / "maps" / f"{grid}.prob.npy").ndim == 2
    assert (tmp_path / "maps" / "grids.mcap").stat().st_size > 0
    installed.run("view", "tour.mcap", "--out", "tour.rrd", cwd=tmp_path)
    assert (tmp_path / "tour.rrd").stat().st_size > 10_000

    assert _package_files(installed.site) == before  # every output went to the working folder
