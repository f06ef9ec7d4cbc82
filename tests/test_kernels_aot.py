"""The map kernels compiled ahead of time (``analysis.aot``, built by the install's hook) are
the JIT's to the bit, are what the grids call when built from today's sources, and spare a build
numba; a stale or missing module falls back to the JIT, or is refused where asked for."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from support.components import require

from analysis import aot, kernel_loader, lgm
from analysis import kernels as jit
from analysis.lgm import LogOddsGrid
from analysis.rebuild import BuildConfig, iter_build
from analysis.sensor_model import ConeModel, LaserModel
from dflog.errors import DflogError
from dflog.world.blueprint import GridFrame
from dflog.world.environments import RECORDINGS

REQUIRED = "DFLOG_REQUIRE_AOT"  # .ci/run: the install compiled them (a C compiler is there)
FRAME = GridFrame(-2.0, -1.5, 0.05, 90, 70)


def built_module() -> object:
    """The current ahead-of-time module, or a skip (a failure under DFLOG_REQUIRE_AOT=1)."""
    module, why = kernel_loader._ahead_of_time()
    require(module is not None, f"the ahead-of-time kernels are {why}", REQUIRED)
    return module


def test_the_grids_call_the_ahead_of_time_kernels_when_they_are_built(
        monkeypatch: pytest.MonkeyPatch) -> None:
    module = built_module()
    monkeypatch.setenv("DFLOG_KERNELS", "auto")  # the default, whatever the caller set
    assert kernel_loader._load() == (module, "aot")
    assert module.source_digest() == aot.source_digest()


def _random_readings(grid_kernels: object, seed: int, monkeypatch: pytest.MonkeyPatch,
                     ) -> LogOddsGrid:
    """One grid through sonar readings and laser scans of every kind the kernels branch on."""
    monkeypatch.setattr(lgm, "kernels", grid_kernels)
    rng = np.random.default_rng(seed)
    grid = LogOddsGrid(FRAME, clamp=(0.12, 0.97) if seed % 2 else None)
    sonar = ConeModel(math.radians(rng.uniform(5, 20)), 3.0, 0.05,
                      no_echo_reach=1.5 if seed % 3 == 0 else math.inf,
                      region_two="floor" if seed % 2 else "murphy")
    for _ in range(60):
        x, y = rng.uniform(-2.5, 3.0), rng.uniform(-2.0, 2.5)  # some poses off the grid
        grid.update_cone(x, y, rng.uniform(-math.pi, math.pi),
                         float(rng.choice([rng.uniform(0.1, 2.9), 3.0, 4.0])), sonar)
    for halfwidth in (math.inf, 0.025, 0.06):  # the window, and the axis walk at two widths
        for beams, spread in ((683, 4.19), (181, math.pi), (40, 1.0)):
            model = LaserModel(spread / (beams - 1) / 2, 5.6, 0.05, on_axis=bool(seed % 2),
                               no_return_reach=2.0 if seed % 3 else math.inf,
                               no_return_neighbours=seed % 4 == 1, axis_halfwidth=halfwidth)
            angles = np.linspace(-spread / 2, spread / 2, beams)
            if beams == 40:  # unevenly spaced
                angles = np.sort(rng.uniform(-spread / 2, spread / 2, beams))
            for _ in range(4):
                ranges = rng.uniform(0.05, 6.5, beams)
                ranges[rng.random(beams) < 0.05] = np.nan
                ranges[rng.random(beams) < 0.05] = np.inf
                grid.update_scan(rng.uniform(-1.5, 2.0), rng.uniform(-1.0, 1.5),
                                 rng.uniform(-math.pi, math.pi), angles, ranges, model)
    return grid


@pytest.mark.parametrize("seed", range(6))
def test_ahead_of_time_and_jit_kernels_agree_to_the_bit(seed: int,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    module = built_module()
    compiled = _random_readings(module, seed, monkeypatch)
    reference = _random_readings(jit, seed, monkeypatch)
    assert compiled.logodds.tobytes() == reference.logodds.tobytes()
    assert np.array_equal(compiled.updates, reference.updates)
    assert compiled.updates.sum() > 10_000  # the readings reached the grid


def test_a_shipped_room_builds_the_same_to_the_bit_with_either_kernels(
        monkeypatch: pytest.MonkeyPatch) -> None:
    module = built_module()
    grids = []
    for grid_kernels in (module, jit):
        monkeypatch.setattr(lgm, "kernels", grid_kernels)
        build = iter_build(RECORDINGS / "env1" / "env1.mcap", BuildConfig(snapshot="end"))
        for _ in build:
            pass
        grids.append((build.sonar_lgm.logodds.tobytes(), build.laser_lgm.logodds.tobytes()))
    assert grids[0] == grids[1]


def test_a_build_with_the_ahead_of_time_kernels_loads_no_numba(tmp_path) -> None:
    built_module()
    code = ("import sys; from analysis import BuildConfig, build_maps; "
            f"build_maps({str(RECORDINGS / 'env1' / 'env1.mcap')!r}, BuildConfig(), "
            f"{str(tmp_path / 'maps')!r}); print(sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('numba', 'llvmlite')))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=300, env={**os.environ, "DFLOG_KERNELS": "auto"})
    assert done.stdout.strip() == "[]"
    assert (tmp_path / "maps" / "fused.prob.npy").is_file()


def test_stale_modules_fall_back_to_the_jit_or_are_refused(
        monkeypatch: pytest.MonkeyPatch) -> None:
    built_module()
    monkeypatch.setattr(aot, "source_digest", lambda: -1)  # as if kernels.py changed since
    module, why = kernel_loader._ahead_of_time()
    assert module is None and "reinstall dflog" in why
    monkeypatch.setenv("DFLOG_KERNELS", "auto")
    assert kernel_loader._load() == (jit, "jit")
    monkeypatch.setenv("DFLOG_KERNELS", "aot")
    with pytest.raises(DflogError, match="DFLOG_KERNELS=aot: the ahead-of-time kernels are "
                                         "built from other sources"):
        kernel_loader._load()


def test_the_kernel_choice_is_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DFLOG_KERNELS", "jit")
    assert kernel_loader._load() == (jit, "jit")
    monkeypatch.setenv("DFLOG_KERNELS", "fast")
    with pytest.raises(DflogError, match=r"DFLOG_KERNELS='fast': expected one of auto, jit, "
                                         "aot"):
        kernel_loader._load()
