"""The viewer in a real browser: headless Debian Chromium through playwright (no download).

Skipped when /usr/bin/chromium is absent, unless QM_PIN_REQUIRE_BROWSER=1 (CI), where the
absence is a failure.  Scene checks walk ``viewer.scene_tree.children`` (``find()`` would
create the nodes it looks for).
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import numpy as np
import pytest

from qm_pin.viewer import export_html, show_motion, start_live
from qm_pin.viewer.browser import (
    CHROMIUM,
    chromium_available,
    chromium_page,
    projected_share,
    scene_matrices,
    seek,
    wait_for_scene,
)
from qm_pin.viewer.server import start_server

REQUIRED = os.environ.get("QM_PIN_REQUIRE_BROWSER") == "1"
LINKS = ["/meshcat/pinocchio/visuals/base_0", "/meshcat/pinocchio/visuals/link1_0",
         "/meshcat/pinocchio/visuals/link2_0"]
PATHS = ["/meshcat/qm_pin/ee_path/<object>"]


@pytest.fixture(scope="module")
def browser_ok() -> None:
    if chromium_available():
        return
    if REQUIRED:
        pytest.fail(f"QM_PIN_REQUIRE_BROWSER=1 but there is no Chromium at {CHROMIUM}")
    pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium to run browser tests)")


def motion(seed: int = 0) -> dict:
    """2 s synthetic motion at 100 Hz: body drifting and rising, arm swinging."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, 201)
    q = np.zeros((len(t), 9))
    q[:, 0], q[:, 2], q[:, 6] = 0.2 * t, 0.5 + 0.1 * t, 1.0
    q[:, 7] = 1.0 * np.sin(np.pi * t / 2)
    q[:, 8] = 0.8 * t / 2
    return {"t": t, "q": q, "rotor_speed": 220 + rng.uniform(-10, 10, (len(t), 4)),
            "targets": np.array([[0.4, 0.0, 0.3]])}


def translation(m: list[float]) -> np.ndarray:
    return np.array(m[12:15])  # column-major 4x4: translation in elements 12..14


def check_scene_and_animation(page, tmp_path: Path, name: str) -> None:
    """Links and EE path exist; scrubbing and playing move link2; screenshot saved."""
    wait_for_scene(page)
    found = scene_matrices(page, LINKS + PATHS)
    for node in LINKS + PATHS:
        assert node in found, f"{node} missing from the page's scene"
    kind = page.evaluate("""() => viewer.scene_tree.children.meshcat.children.qm_pin
        .children.ee_path.children['<object>'].object.type""")
    assert kind == "Mesh"  # a tube of PATH_RADIUS: WebGL draws every line 1 px wide
    assert page.evaluate("() => viewer.animator.duration") == pytest.approx(2.0, abs=0.05)
    seek(page, 0.0)
    start = translation(scene_matrices(page, LINKS[2:])[LINKS[2]])
    seek(page, 1.5)
    scrubbed = translation(scene_matrices(page, LINKS[2:])[LINKS[2]])
    assert np.linalg.norm(scrubbed - start) > 0.05, "scrubbing did not move link2"
    seek(page, 0.0)
    page.evaluate("() => { viewer.animator.reset(); viewer.animator.play(); }")
    page.wait_for_timeout(700)
    played = translation(scene_matrices(page, LINKS[2:])[LINKS[2]])
    assert np.linalg.norm(played - start) > 0.01, "playing did not move link2"
    shot = tmp_path / f"{name}.png"
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 10_000


def test_exported_html_plays_offline(browser_ok, tmp_path):
    html = export_html(motion(), tmp_path / "motion.html")
    requests: list[str] = []
    with chromium_page() as page:
        page.on("request", lambda r: requests.append(r.url))
        page.goto(html.as_uri())
        check_scene_and_animation(page, tmp_path, "offline")
    foreign = [u for u in requests if not u.startswith(("file://", "data:"))]
    assert not foreign, f"the offline page asked the network for {foreign[:3]}"


def test_live_page_shows_the_motion(browser_ok, tmp_path):
    server, vis = start_live()
    try:
        show_motion(vis, motion())
        with chromium_page() as page:
            page.goto(server.web_url)
            check_scene_and_animation(page, tmp_path, "live")
    finally:
        server.stop()
    assert server.process.poll() is not None


#: Least share of the picture the robot's projected bounding box covers with --follow
#: (measured 0.16 at t = 0 and 0.11 at t = 1.9 s on motion()).
MIN_FOLLOW_SHARE = 0.08


def inside(found: dict) -> bool:
    """The projected box lies in the picture (normalised device coordinates within -1..1)."""
    return found["behind"] == 0 and min(found["ndc_min"]) > -1 and max(found["ndc_max"]) < 1


def check_follow(page) -> None:
    wait_for_scene(page)
    for t in (0.0, 1.0, 1.9):  # the body moves 0.4 m in X and 0.2 m up meanwhile
        seek(page, t)
        robot = projected_share(page)
        assert inside(robot) and robot["share"] >= MIN_FOLLOW_SHARE, (t, robot)
        centre = (np.array(robot["ndc_min"]) + np.array(robot["ndc_max"])) / 2
        assert np.all(np.abs(centre) < 0.4), (t, robot)
    # control: the measure follows the camera (3x farther: ~1/9 of the share)
    page.evaluate("() => { viewer.camera.position.multiplyScalar(3); viewer.render(); }")
    assert projected_share(page)["share"] < MIN_FOLLOW_SHARE / 3


def test_follow_keeps_the_robot_large_and_centred(browser_ok, tmp_path):
    html = export_html(motion(), tmp_path / "follow.html", follow=True)
    with chromium_page() as page:
        page.goto(html.as_uri())
        check_follow(page)
    server, vis = start_live()  # the live viewer, as `qm-pin view RESULTS --follow`
    try:
        show_motion(vis, motion(), follow=True)
        with chromium_page() as page:
            page.goto(server.web_url)
            check_follow(page)
    finally:
        server.stop()


def non_loopback_addresses() -> list[str]:
    """This machine's own IPv4 addresses outside 127/8 (from /proc/net/fib_trie)."""
    lines = Path("/proc/net/fib_trie").read_text().splitlines()
    out = []
    for prev, line in zip(lines[:-1], lines[1:], strict=True):
        if "/32 host LOCAL" in line:
            addr = prev.split()[-1]
            if not addr.startswith("127.") and addr not in out:
                out.append(addr)
    return out


def can_connect(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=2):
            return True
    except OSError:
        return False


def test_live_server_is_unreachable_off_loopback(browser_ok):
    addresses = non_loopback_addresses()
    if not addresses:
        pytest.skip("this machine has no non-loopback IPv4 address to try")
    with start_server(host="0.0.0.0") as open_server:  # control: the probe can succeed
        assert can_connect(addresses[0], open_server.port)
    with start_server() as server:
        assert can_connect("127.0.0.1", server.port)
        for addr in addresses:
            assert not can_connect(addr, server.port), f"reachable on {addr}"
        with chromium_page() as page:  # and the page itself loads on loopback
            page.goto(server.web_url)
            page.wait_for_selector("canvas", timeout=15000)
    assert server.process.poll() is not None
