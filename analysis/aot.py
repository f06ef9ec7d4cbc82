"""The map kernels compiled ahead of time: ``analysis.kernels``' three entry points built by
``numba.pycc`` into the extension module ``analysis._kernels_aot``, so that a build loads no
numba at all (its import and target set-up are 1.3 s of a 2.2 s cold build of a shipped room;
docs/architecture.md, "Cold start").

Run at install time by the wheel's build hook (``hatch_build.py``), never by a command:

    python -m analysis.aot OUT_DIR

for the CPU it runs on, or the one ``DFLOG_AOT_CPU`` names (a wheel for other machines).

The module is the same code as the JIT's: the same numba front end and LLVM, the same
``error_model="numpy"``, for this machine's CPU, so the maps are the same to the bit
(``tests/test_kernels_aot.py``). It records the digest of the sources it was built from
(``source_digest``); ``analysis.kernel_loader`` takes it only while they are unchanged.

``numba.pycc`` is numba's own ahead-of-time compiler (pending deprecation in numba, still
shipped): no other tool compiles numba code without numba at run time.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import sys
from collections.abc import Callable
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path
from typing import Any

MODULE = "_kernels_aot"
ROOT = Path(__file__).resolve().parent.parent
# What the compiled code is made of: the kernels and the angle wrap they inline.
SOURCES = (ROOT / "analysis" / "kernels.py", ROOT / "dflog" / "world" / "se2.py")

_F2, _I2, _F1 = "f8[:, ::1]", "i4[:, ::1]", "f8[::1]"
# The signatures the grids call the kernels with (``analysis.lgm.LogOddsGrid``): C-contiguous
# float64 log-odds, int32 counts, float64 parameters, Python floats, ints and bools.
SIGNATURES = {
    "cone_update": f"i8({_F2}, {_I2}, {_F1}, f8, f8, f8, f8, {_F1})",
    "scan_update": (f"i8({_F2}, {_I2}, f8, f8, f8, f8, f8, f8, {_F1}, {_F1}, f8, f8, f8, f8, "
                    "f8, f8, f8, b1, f8, b1, f8)"),
    "axis_scan_update": (f"i8({_F2}, {_I2}, i8[:, ::1], i8, f8[:, ::1], i8[:, ::1], i8[::1], "
                         f"f8, f8, f8, f8, f8, f8, {_F1}, {_F1}, f8, f8, f8, f8, f8, f8, f8, b1, "
                         "f8, b1, f8, f8)"),
}


def source_digest() -> int:
    """The first 63 bits of the sha256 of the kernels' sources."""
    digest = hashlib.sha256()
    for path in SOURCES:
        digest.update(path.read_bytes())
    return int.from_bytes(digest.digest()[:8], "little") >> 1


def _entry(name: str, kernel: Any) -> Callable[..., int]:
    """A function of the kernel's parameters that calls it. pycc compiles what it exports with
    Python's error model (zero-division checks, 20 % slower on the axis walk); through this
    call the kernel keeps its own ``error_model="numpy"``, as under the JIT."""
    params = ", ".join(inspect.signature(kernel.py_func).parameters)
    namespace = {"kernel": kernel}
    exec(f"def {name}({params}):\n    return kernel({params})\n", namespace)
    return namespace[name]  # type: ignore[return-value]


def build(out_dir: Path) -> Path:
    """Compile the kernels into ``out_dir``; returns the extension module's path."""
    from numba.pycc import CC

    from analysis import kernels

    cc = CC(MODULE)
    cc.output_dir = str(out_dir)
    # built where it runs (an install compiles it on that machine); a wheel for other machines
    # names their oldest CPU, e.g. DFLOG_AOT_CPU=x86-64-v2 (LLVM's names)
    cc.target_cpu = os.environ.get("DFLOG_AOT_CPU", "host")
    cc.verbose = False
    for name, signature in SIGNATURES.items():
        cc.export(name, signature)(_entry(name, getattr(kernels, name).kernel))
    digest = source_digest()
    namespace: dict[str, object] = {}
    exec(f"def source_digest():\n    return {digest}\n", namespace)  # a constant to export
    cc.export("source_digest", "i8()")(namespace["source_digest"])
    cc.compile()
    return out_dir / f"{MODULE}{EXTENSION_SUFFIXES[0]}"


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m analysis.aot OUT_DIR")
    print(build(Path(sys.argv[1])))
