"""The wheel's build hook: compiles the map kernels ahead of time (``analysis.aot``) into the
wheel, or, for an editable install (``uv sync``), beside their sources, so that a build loads no
numba (docs/architecture.md, "Cold start").

It needs a C compiler where dflog is installed. Without one (or if the compile fails for any
other reason) the install goes on without the module and says so: the kernels then compile on
their first use through numba's JIT, as they always did, to the same maps.
``DFLOG_BUILD_KERNELS=0`` skips the compile.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from hatchling.builders.hooks.plugin.interface import BuildHookInterface


class KernelsAheadOfTime(BuildHookInterface):
    PLUGIN_NAME = "custom"

    def initialize(self, version: str, build_data: dict[str, Any]) -> None:
        if os.environ.get("DFLOG_BUILD_KERNELS", "1") == "0":
            return
        root = Path(self.root)
        editable = version == "editable"
        self._scratch = None if editable else Path(tempfile.mkdtemp(prefix="dflog-aot-"))
        out = self._scratch or root / "analysis"
        done = subprocess.run([sys.executable, "-m", "analysis.aot", str(out)], cwd=root,
                              capture_output=True, text=True, check=False)
        if done.returncode != 0:
            why = (done.stderr.strip().splitlines() or ["no message"])[-1]
            self.app.display_warning(
                f"dflog: the map kernels were not compiled ahead of time ({why}); they will "
                "compile on first use through numba's JIT instead (the same maps, a slower "
                "start)")
            return
        built = Path(done.stdout.strip().splitlines()[-1])
        self.app.display_info(f"dflog: map kernels compiled ahead of time: {built.name}")
        if not editable:
            build_data["force_include"][str(built)] = f"analysis/{built.name}"
            build_data["pure_python"] = False
            build_data["infer_tag"] = True

    def finalize(self, version: str, build_data: dict[str, Any], artifact_path: str) -> None:
        """The wheel holds its copy of the module now: the scratch folder goes."""
        if getattr(self, "_scratch", None) is not None:
            shutil.rmtree(self._scratch, ignore_errors=True)
