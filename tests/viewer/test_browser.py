"""A real browser: headless Chromium loads the served viewer and the exported HTML page, and the
screenshots show a rendered scene; the same page with nothing to draw stays blank (so the check
can fail). Screenshots are kept in runs/test-artefacts/."""

from __future__ import annotations

import numpy as np
import pytest

from gcut3r.io.scene_folder import find_scenes
from gcut3r.viewer.access import viewer_url
from gcut3r.viewer.app import export_html, free_port, serve
from gcut3r.viewer.layers import ViewSettings
from tests.viewer.browser import chromium, keep_artefact, scene_pixels, screenshot


@pytest.fixture(autouse=True)
def _needs_chromium():
    chromium()


def _served_screenshot(folder, settings, tmp_path, name):
    port = free_port()
    server, _ = serve(find_scenes(folder), settings, port=port)
    try:
        # the printed URL: its token becomes the cookie that the page's socket must carry
        return screenshot(viewer_url(server), tmp_path / name, tmp_path / f"profile-{name}")
    finally:
        server.stop()


def test_the_served_viewer_renders_the_scene(folder, tmp_path):
    shot = _served_screenshot(folder["root"], ViewSettings(conf_threshold=1.0), tmp_path, "viewer.png")
    keep_artefact(tmp_path / "viewer.png", "viewer.png")
    empty = _served_screenshot(
        folder["root"],
        ViewSettings(conf_threshold=100.0, frusta=False, trajectory=False, prior_trajectory=False),
        tmp_path,
        "viewer_empty.png",
    )
    full, blank = scene_pixels(shot), scene_pixels(empty)
    assert full > 0.03, f"the rendered scene covers only {full:.1%} of the canvas"
    assert blank < 0.005, f"the empty scene covers {blank:.1%}"
    # the scene's own colours are on screen: many distinct colours, not a flat fill
    h, w = shot.shape[:2]
    assert len(np.unique(shot[h // 4 :, : int(0.7 * w)].reshape(-1, 3) // 8, axis=0)) > 100


def test_the_exported_page_renders_offline(folder, tmp_path):
    page = tmp_path / "scene.html"
    export_html(find_scenes(folder["root"])[folder["root"].name], page, ViewSettings(conf_threshold=1.0))
    shot = screenshot(page.as_uri(), tmp_path / "export.png", tmp_path / "profile-export")
    keep_artefact(tmp_path / "export.png", "export.png")
    assert scene_pixels(shot) > 0.03
    nothing = ViewSettings(conf_threshold=100.0, frusta=False, trajectory=False, prior_trajectory=False)
    export_html(find_scenes(folder["root"])[folder["root"].name], tmp_path / "empty.html", nothing)
    empty = screenshot((tmp_path / "empty.html").as_uri(), tmp_path / "export_empty.png", tmp_path / "profile-e")
    assert scene_pixels(empty) < 0.005
