"""The paper scenario end to end: `qm-pin simulate` writes results.html, and that page plays
in headless Chromium with the robot visible (links, end-effector path, motion when played).

Skipped without /usr/bin/chromium unless QM_PIN_REQUIRE_BROWSER=1 (CI), then it fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from qm_pin.cli import main
from qm_pin.viewer.browser import chromium_page, scene_matrices
from qm_pin.viewer.browser import projected_share, seek, wait_for_scene

#: Least share of the 1024 x 768 picture that the robot's projected bounding box covers at
#: t = 0 on the page `qm-pin simulate` writes.  Measured: 0.036 with the framing fitted to
#: the robot and its paths; the camera before it (distance 0.9 x the scene's diagonal,
#: aimed at the centre of the points) gave 0.013.
MIN_ROBOT_SHARE = 0.03

LINK2 = "/meshcat/pinocchio/visuals/link2_0"
NODES = ["/meshcat/pinocchio/visuals/base_0", "/meshcat/pinocchio/visuals/link1_0", LINK2,
         "/meshcat/qm_pin/ee_path/<object>", "/meshcat/qm_pin/ee_desired/<object>"]


def test_paper_scenario_html_plays_in_chromium(tmp_path, chromium):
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
        robot = projected_share(page)  # the page's own three.js camera and scene
        assert robot["behind"] == 0 and min(robot["ndc_min"]) > -1 and max(robot["ndc_max"]) < 1
        assert robot["share"] >= MIN_ROBOT_SHARE, robot
        for path in ("/meshcat/qm_pin/ee_path", "/meshcat/qm_pin/ee_desired"):
            seen = projected_share(page, path)  # the whole path is in the picture too
            assert seen["vertices"] > 0 and seen["behind"] == 0, path
            assert min(seen["ndc_min"]) >= -1 and max(seen["ndc_max"]) <= 1, (path, seen)
        start = np.array(scene_matrices(page, [LINK2])[LINK2][12:15])
        seek(page, 6.0)
        later = np.array(scene_matrices(page, [LINK2])[LINK2][12:15])
        # the body flies 1 m in X, Y and Z: link 2 moves by about sqrt(3) m
        assert np.linalg.norm(later - start) > 1.0
        page.screenshot(path=str(tmp_path / "paper.png"))
    assert (tmp_path / "paper.png").stat().st_size > 10_000
