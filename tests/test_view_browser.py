"""The view as a user sees it: the shipped sample session served to the Rerun web viewer, opened
in headless Chromium, every panel checked for content in the screenshot (saved to
test-artifacts/view.png)."""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from support.components import require

from analysis.view import write_view
from analysis.view.layout import MAP_ROW_SHARE, PANELS, PLOT_ROW_SHARE, ROWS, Contents
from analysis.view.render import ViewPlan
from analysis.view.serve import start_web_viewer

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "recordings" / "env1" / "env1.mcap"
ARTIFACT = REPO / "test-artifacts" / "view.png"
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_FLAGS = ["--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
                  "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run"]
WIDTH, HEIGHT = 1600, 1000  # a laptop's browser window, where every panel must be readable
# The viewer's top bar and time panel; between them the layout's rows (maps, maps, plots).
TOP_BAR, TIME_PANEL = 36, 36
ROW_SHARES = (MAP_ROW_SHARE, MAP_ROW_SHARE, PLOT_ROW_SHARE)
RENDER_DEADLINE_S = 150.0  # SwiftShader renders the first frames slowly on a shared core


@dataclass(frozen=True)
class Panel:
    name: str
    row: int
    column: int
    columns: int  # views in its row
    kind: str  # "map", "3d", "plot", "log"


KINDS = {"Spatial2DView": "map", "Spatial3DView": "3d", "TimeSeriesView": "plot",
         "TextLogView": "log"}


def shown_panels(contents: Contents) -> list[Panel]:
    """The panels the layout shows for these contents, row by row, from the registered panels
    (``analysis.view.layout.PANELS``): a newly registered panel is checked here unchanged."""
    rows = [[view for panel in PANELS if panel.row == row
             and (view := panel.view(contents)) is not None] for row in ROWS]
    rows = [views for views in rows if views]
    return [Panel(view.name, r, c, len(views), KINDS[type(view).__name__])
            for r, views in enumerate(rows) for c, view in enumerate(views)]


def panel_pixels(screenshot: np.ndarray, panel: Panel) -> np.ndarray:
    """The middle of a panel (a fifth trimmed off every side: no title bar, no borders)."""
    usable = HEIGHT - TOP_BAR - TIME_PANEL
    edges = np.concatenate([[0.0], np.cumsum(ROW_SHARES)]) / sum(ROW_SHARES) * usable + TOP_BAR
    top, bottom = edges[panel.row], edges[panel.row + 1]
    left = WIDTH * panel.column / panel.columns
    right = WIDTH * (panel.column + 1) / panel.columns
    dy, dx = (bottom - top) / 5, (right - left) / 5
    return screenshot[int(top + dy):int(bottom - dy), int(left + dx):int(right - dx)]


def share(mask: np.ndarray) -> float:
    return float(mask.mean())


def content_problem(pixels: np.ndarray, kind: str) -> str | None:
    """Why a panel does not show what it should, or None. Maps: free cells (white) and texture;
    3D: the red boxes; plots: coloured lines; the log: rows of light text."""
    rgb = pixels[..., :3].astype(np.int16)
    spread = rgb.max(axis=-1) - rgb.min(axis=-1)
    if kind == "map":
        white = share((rgb > 215).all(axis=-1))
        texture = float(rgb.std())
        return None if white > 0.05 and texture > 30 else (
            f"white share {white:.3f}, texture {texture:.1f}")
    if kind == "3d":
        red = share((rgb[..., 0] > 110) & (rgb[..., 1] < 90) & (rgb[..., 2] < 90))
        return None if red > 0.02 else f"red box share {red:.4f}"
    if kind == "plot":
        coloured = share(spread > 80)
        return None if coloured > 0.003 else f"coloured share {coloured:.4f}"
    light = share((rgb > 150).all(axis=-1))
    return None if light > 0.005 else f"text share {light:.4f}"


@pytest.mark.slow  # measured over 3 s (pytest --durations)
def test_every_panel_of_the_web_viewer_shows_content(tmp_path: Path, free_ports) -> None:
    require(CHROMIUM.exists(), "needs Debian's chromium at /usr/bin/chromium "
            "(apt-get install chromium)", "DFLOG_REQUIRE_BROWSER")
    from playwright.sync_api import sync_playwright

    rrd = tmp_path / "env1.rrd"
    write_view(SAMPLE, rrd)
    panels = shown_panels(ViewPlan(SAMPLE).contents())
    # the sample shows every map, 3D, plot and log kind, in the three rows the geometry knows
    assert {p.kind for p in panels} == set(KINDS.values()) and len(ROW_SHARES) == 3
    assert max(p.row for p in panels) == 2 and len(panels) >= 10
    web, grpc = free_ports(2)
    viewer = start_web_viewer(rrd, web_port=web.release(), grpc_port=grpc.release())
    problems: dict[str, str | None] = {}
    crashes: list[str] = []
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=str(CHROMIUM),
                                                 args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
            # every wait (the page load, each screenshot) may take as long as the deadline,
            # not Playwright's 30 s default
            page.set_default_timeout(RENDER_DEADLINE_S * 1000)
            page.on("pageerror", lambda error: crashes.append(str(error)))
            page.on("console", lambda message: crashes.append(message.text)
                    if "panicked" in message.text else None)
            page.goto(viewer.url)
            deadline = time.monotonic() + RENDER_DEADLINE_S
            while True:
                page.wait_for_timeout(3000)
                left_s = max(deadline - time.monotonic(), 30.0)
                png = page.screenshot(timeout=left_s * 1000)
                shot = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
                problems = {p.name: content_problem(panel_pixels(shot, p), p.kind)
                            for p in panels}
                if crashes or not any(problems.values()) or time.monotonic() > deadline:
                    break
            browser.close()
    finally:
        viewer.stop()
    ARTIFACT.parent.mkdir(exist_ok=True)
    ARTIFACT.write_bytes(png)
    assert not crashes, crashes
    assert {name: why for name, why in problems.items() if why} == {}
