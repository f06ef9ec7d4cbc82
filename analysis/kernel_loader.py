"""The map kernels as the grids call them: compiled ahead of time when the install built them
from the current sources (``analysis.aot``), else numba's JIT of ``analysis.kernels``.

``kernels`` is one module or the other; both give ``cone_update``, ``scan_update`` and
``axis_scan_update`` with the same signatures and the same results to the bit. The ahead-of-time
module loads in milliseconds without numba; the JIT's first call in a process costs about 1.3 s
of numba's import and set-up (docs/architecture.md, "Cold start").

``DFLOG_KERNELS`` picks: ``auto`` (the default: ahead of time when built and current), ``jit``
(always numba's JIT) or ``aot`` (ahead of time, or an error saying why not).
"""

from __future__ import annotations

import os
from types import ModuleType

from dflog.errors import DflogError

# Window cells per cell of the axis walk's bound at break-even (the bound overestimates the cells
# the walk visits several times over): measured on the Intel log and a simulated Hokuyo drive.
AXIS_COST_PER_WINDOW_CELL = 0.3
CHOICES = ("auto", "jit", "aot")


def _ahead_of_time() -> tuple[ModuleType | None, str]:
    """The ahead-of-time module if it is built and current, else None and why not."""
    try:
        from analysis import _kernels_aot  # type: ignore[attr-defined]
    except ImportError as error:
        return None, f"not built ({error})"
    from analysis.aot import source_digest

    if _kernels_aot.source_digest() != source_digest():
        return None, ("built from other sources than today's analysis/kernels.py and "
                      "dflog/world/se2.py: reinstall dflog (uv sync --reinstall-package dflog)")
    return _kernels_aot, "built and current"


def _load() -> tuple[ModuleType, str]:
    choice = os.environ.get("DFLOG_KERNELS", "auto")
    if choice not in CHOICES:
        raise DflogError(f"DFLOG_KERNELS={choice!r}: expected one of {', '.join(CHOICES)}")
    if choice != "jit":
        module, why = _ahead_of_time()
        if module is not None:
            return module, "aot"
        if choice == "aot":
            raise DflogError(f"DFLOG_KERNELS=aot: the ahead-of-time kernels are {why}")
    from analysis import kernels as jit

    return jit, "jit"


kernels, KIND = _load()
