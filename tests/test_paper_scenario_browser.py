"""The paper scenario end to end: `qm-pin simulate` writes results.html, and that page plays
in headless Chromium with the robot visible (links, end-effector path, motion when played).

Skipped without /usr/bin/chromium unless QM_PIN_REQUIRE_BROWSER=1 (CI), then it fails.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from qm_pin.cli import main
from qm_pin.viewer.browser import CHROMIUM, chromium_available, chromium_page, scene_matrices
from qm_pin.viewer.browser import seek, wait_for_scene

LINK2 = "/meshcat/pinocchio/visuals/link2_0"
NODES = ["/meshcat/pinocchio/visuals/base_0", "/meshcat/pinocchio/visuals/link1_0", LINK2,
         "/meshcat/qm_pin/ee_path/<object>", "/meshcat/qm_pin/ee_desired/<object>"]


def test_paper_scenario_html_plays_in_chromium(tmp_path):
    if not chromium_available():
        if os.environ.get("QM_PIN_REQUIRE_BROWSER") == "1":
            pytest.fail(f"QM_PIN_REQUIRE_BROWSER=1 but there is no Chromium at {CHROMIUM}")
        pytest.skip(f"no Chromium at {CHROMIUM}")
    out = tmp_path / "paper"
    assert main(["simulate", "--scenario", "paper", "--controller", "exact", "--out", str(out),
                 "--no-progress"]) == 0
    html = out / "results.html"
    assert html.exists() and (out / "results.npz").exists() and (out / "fig7.png").exists()
    with chromium_page() as page:
        page.goto(html.resolve().as_uri())
        wait_for_scene(page)
        found = scene_matrices(page, NODES)
        for node in NODES:
            assert node in found, f"{node} missing from the page's scene"
        duration = page.evaluate("() => viewer.animator.duration")
        assert duration == pytest.approx(7.0, abs=0.1)  # the paper scenario: 7 s at speed 1
        seek(page, 0.0)
        start = np.array(scene_matrices(page, [LINK2])[LINK2][12:15])
        seek(page, 6.0)
        later = np.array(scene_matrices(page, [LINK2])[LINK2][12:15])
        # the body flies 1 m in X, Y and Z: link 2 moves by about sqrt(3) m
        assert np.linalg.norm(later - start) > 1.0
        page.screenshot(path=str(tmp_path / "paper.png"))
    assert (tmp_path / "paper.png").stat().st_size > 10_000
