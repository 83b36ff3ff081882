"""The viewer page of another vehicle (Borinot, six rotors) in a real browser: its own URDF
meshes move and one thrust arrow per thruster is drawn (pattern of test_viewer_browser.py)."""

from __future__ import annotations

import numpy as np
import pytest

from qm_pin.viewer.browser import chromium_page, scene_matrices, seek, wait_for_scene

from test_viewer_browser import browser_ok, translation  # noqa: F401  (fixture)


@pytest.fixture(scope="module")
def borinot_page(tmp_path_factory):
    from ocp import canonical
    from ocp.run import optimize
    from ocp.vehicles import vehicle_named

    vehicle, actuation = vehicle_named("borinot")
    pb = canonical(knots=10, vehicle=vehicle, actuation=actuation)
    out = tmp_path_factory.mktemp("borinot")
    outcome = optimize(pb, "ipopt", out, max_iter=200)
    return out / "trajectory.html", outcome.solution


def test_borinot_page_moves_its_meshes(browser_ok, borinot_page, tmp_path):  # noqa: F811
    html, sol = borinot_page
    with chromium_page() as page:
        page.goto(html.as_uri())
        wait_for_scene(page)
        visuals = page.evaluate("""() => Object.keys(viewer.scene_tree.children.meshcat
            .children.pinocchio.children.visuals.children)""")
        assert any("borinot" in v for v in visuals) and any("flying_arm" in v for v in visuals)
        rotors = page.evaluate("""() => Object.keys(viewer.scene_tree.children.meshcat
            .children.qm_pin.children.rotors.children)""")
        assert sorted(rotors) == [f"rotor{j}" for j in range(1, 7)]
        arm = next(f"/meshcat/pinocchio/visuals/{v}" for v in visuals if "link2" in v)
        assert page.evaluate("() => viewer.animator.duration") == pytest.approx(2.0, abs=0.1)
        seek(page, 0.0)
        start = translation(scene_matrices(page, [arm])[arm])
        seek(page, 2.0)
        end = translation(scene_matrices(page, [arm])[arm])
        # the arm's mesh follows the optimal motion: it moves as far as the end effector does
        ee = sol.ee_position()
        assert np.linalg.norm(end - start) > 0.3 * np.linalg.norm(ee[-1] - ee[0])
        page.screenshot(path=str(tmp_path / "borinot.png"))
    assert (tmp_path / "borinot.png").stat().st_size > 10_000


def test_qm_pin_view_opens_another_vehicles_results(borinot_page, tmp_path):
    from qm_pin.cli import main

    html, _ = borinot_page
    out = tmp_path / "view.html"
    assert main(["view", str(html.with_name("trajectory.npz")), "--html", str(out)]) == 0
    # the same scene as the page optimize wrote (Borinot's meshes are most of its bytes)
    assert out.stat().st_size == pytest.approx(html.stat().st_size, rel=0.01)
    assert out.stat().st_size > 1_000_000
