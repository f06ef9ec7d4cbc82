"""The live view as an operator sees it: `dflog record --serve` of the emulated rig, opened in
headless Chromium while the session runs; the map panels fill and the maps grow between two
screenshots (the last one saved to test-artifacts/live-view.png)."""

from __future__ import annotations

import io
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from support.components import require
from test_view_browser import (
    CHROMIUM,
    CHROMIUM_FLAGS,
    HEIGHT,
    RENDER_DEADLINE_S,
    WIDTH,
    Panel,
    content_problem,
    panel_pixels,
)

REPO = Path(__file__).resolve().parents[1]
EMULATED_RIG = REPO / "recorders" / "rigs" / "emulated.toml"
ARTIFACT = REPO / "test-artifacts" / "live-view.png"
MAP_PANELS = (
    Panel("Conventional (Stepan approach)", 0, 1, 4, "map"),
    Panel("Fused DF map", 0, 2, 4, "map"),
    Panel("Sonar LGM", 1, 0, 4, "map"),
    Panel("Laser LGM", 1, 1, 4, "map"),
    Panel("DF laser", 1, 3, 4, "map"),
)
GROWTH_WAIT_MS = 20_000


def known_share(pixels: np.ndarray) -> float:
    """Share of a map panel's pixels that are mapped cells (grey to white), not the unknown
    blue or the dark background."""
    rgb = pixels[..., :3].astype(np.int16)
    grey = (rgb.max(axis=-1) - rgb.min(axis=-1)) < 25
    return float((grey & (rgb.mean(axis=-1) > 100)).mean())


def screenshot(page) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB"))


@pytest.mark.slow
def test_a_served_session_shows_the_maps_growing_in_a_browser(tmp_path: Path,
                                                              free_ports) -> None:
    require(CHROMIUM.exists(), "needs Debian's chromium at /usr/bin/chromium "
            "(apt-get install chromium)", "DFLOG_REQUIRE_BROWSER")
    from playwright.sync_api import sync_playwright

    web, grpc = free_ports(2)
    web_port, grpc_port = web.release(), grpc.release()
    recorder = subprocess.Popen(
        [str(Path(sys.executable).parent / "dflog"), "record", "--rig", str(EMULATED_RIG),
         "--out", str(tmp_path / "session.mcap"), "--duration", "600", "--serve",
         "--port", str(web_port), "--grpc-port", str(grpc_port)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        url = None
        for line in recorder.stdout:
            if "serving the live view at" in line:
                url = line.split(" at ", 1)[1].split()[0]
                break
        assert url, "the recorder's live view printed no address"
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM),
                                                 args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
            page.set_default_timeout(RENDER_DEADLINE_S * 1000)
            page.goto(url)
            deadline = time.monotonic() + RENDER_DEADLINE_S
            while True:
                page.wait_for_timeout(3000)
                first = screenshot(page)
                problems = {p.name: content_problem(panel_pixels(first, p), p.kind)
                            for p in MAP_PANELS}
                if not any(problems.values()) or time.monotonic() > deadline:
                    break
            page.wait_for_timeout(GROWTH_WAIT_MS)
            second = screenshot(page)
            browser.close()
    finally:
        recorder.send_signal(signal.SIGINT)
        recorder.wait(timeout=120)
    ARTIFACT.parent.mkdir(exist_ok=True)
    Image.fromarray(second).save(ARTIFACT)
    assert {name: why for name, why in problems.items() if why} == {}
    laser = MAP_PANELS[3]
    before = known_share(panel_pixels(first, laser))
    after = known_share(panel_pixels(second, laser))
    assert after > before, f"the laser LGM did not grow: {before:.3f} -> {after:.3f}"
    assert recorder.returncode == 130  # Ctrl-C stopped the session and its view
