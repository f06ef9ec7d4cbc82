"""`dflog demo` on a fresh checkout: every stage runs and leaves its files."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dflog.recording.reader import open_recording
from dflog.world.blueprint import load_map_server


@pytest.mark.slow  # measured over 3 s (pytest --durations)
def test_demo_records_builds_views_and_says_what_next(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    done = subprocess.run([sys.executable, "-m", "dflog.app.cli", "demo", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    text = done.stdout
    for stage in ("1. a recording", "2. dflog info", "3. the maps", "4. the Rerun view", "next:"):
        assert stage in text
    rec = open_recording(out / "env1.mcap")
    assert rec.session["environment"] == "env1"
    assert rec.channels["/scan"].message_count > 500
    for grid in ("sonar", "laser", "conventional", "df_sonar", "df_laser", "fused"):
        prob = np.load(out / "maps" / f"{grid}.prob.npy")
        assert prob.shape == (140, 160)
        assert load_map_server(out / "maps" / f"{grid}.yaml").data.shape == (140, 160)
        assert f"\n{grid} " in text  # its MATCH line
    assert "P1" in text and "P4" in text  # Table 1 rows
    assert (out / "env1.rrd").stat().st_size > 100_000
    assert f"uv run rerun {out / 'env1.rrd'}" in text
