"""`qm-pin mpc` end to end in a browser: its results.html plays in headless Chromium with the
robot, the actual end-effector path, the reference path and the predicted horizons.

Skipped without /usr/bin/chromium unless QM_PIN_REQUIRE_BROWSER=1 (CI), then it fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from qm_pin.cli import main
from qm_pin.viewer.browser import chromium_page, scene_matrices
from qm_pin.viewer.browser import projected_share, seek, wait_for_scene

LINK2 = "/meshcat/pinocchio/visuals/link2_0"
NODES = ["/meshcat/pinocchio/visuals/base_0", LINK2, "/meshcat/qm_pin/ee_path/<object>",
         "/meshcat/qm_pin/ee_desired/<object>",
         "/meshcat/qm_pin/mpc_horizons/0/<object>", "/meshcat/qm_pin/mpc_horizons/3/<object>"]


def test_mpc_page_shows_actual_and_reference_paths(tmp_path, chromium):
    out = tmp_path / "mpc"
    # the canonical optimum tracked for its 2 s and 0.5 s of hold, Euler prediction model
    assert main(["mpc", "--step", "euler", "--hold", "0.5", "--out", str(out),
                 "--quiet"]) == 0
    html = out / "results.html"
    with chromium_page() as page:
        page.goto(html.resolve().as_uri())
        wait_for_scene(page)
        found = scene_matrices(page, NODES)
        for node in NODES:
            assert node in found, f"{node} missing from the page's scene"
        assert page.evaluate("() => viewer.animator.duration") == pytest.approx(2.5, abs=0.05)
        for path in ("/meshcat/qm_pin/ee_path", "/meshcat/qm_pin/ee_desired"):
            seen = projected_share(page, path)
            assert seen["vertices"] > 0 and seen["behind"] == 0, path
        seek(page, 0.0)
        start = np.array(scene_matrices(page, [LINK2])[LINK2][12:15])
        seek(page, 2.0)
        later = np.array(scene_matrices(page, [LINK2])[LINK2][12:15])
        # the end effector reaches from (-0.1, 0, -0.25) to (0.6, -0.3, 0.4): ~1 m
        assert np.linalg.norm(later - start) > 0.5
        page.screenshot(path=str(tmp_path / "mpc.png"))
        assert (tmp_path / "mpc.png").stat().st_size > 10_000
