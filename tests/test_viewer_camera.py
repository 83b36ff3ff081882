"""Viewer framing, path tubes, link colours and --follow, without a browser.

The browser side (the robot's share of the rendered picture, from the page's own three.js
camera) is in test_viewer_browser.py.
"""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest
import umsgpack

from qm_pin import cli
from qm_pin.viewer import export_html, load_motion
from qm_pin.viewer.scene import (
    CAMERA_DIRECTION,
    CAMERA_FOV_DEG,
    CAMERA_MIN_ASPECT,
    LINK_COLORS,
    PATH_RADIUS,
    fit_distance,
    tube_mesh,
)


def decoded(html: str) -> list[dict]:
    blobs = re.findall(r'"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"', html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def motion(seed: int = 1) -> dict:
    """1 s: the body flies 0.6 m in X and 0.3 m up, the arm swings."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, 101)
    q = np.zeros((len(t), 9))
    q[:, 0], q[:, 2], q[:, 6] = 0.6 * t, 0.5 + 0.3 * t, 1.0
    q[:, 7], q[:, 8] = np.sin(np.pi * t), 0.5 * t
    return {"t": t, "q": q, "rotor_speed": 220 + rng.uniform(-5, 5, (len(t), 4))}


def distance_to_polyline(p: np.ndarray, pts: np.ndarray) -> float:
    a, b = pts[:-1], pts[1:]
    ab = b - a
    s = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    return float(np.min(np.linalg.norm(a + s[:, None] * ab - p, axis=1)))


def test_tube_surrounds_the_polyline_at_its_radius():
    rng = np.random.default_rng(0)
    pts = np.cumsum(rng.uniform(-0.05, 0.05, (40, 3)), axis=0)
    pts = np.vstack([pts[:10], pts[9:10], pts[10:]])  # a repeated point is dropped
    vertices, faces = tube_mesh(pts, 0.004, sides=8)
    assert vertices.shape == (40 * 8, 3) and faces.shape == (2 * 8 * 39, 3)
    assert faces.max() == len(vertices) - 1 and faces.min() == 0
    # every ring vertex is one radius from its own centre, off the curve's axis
    rings = vertices.reshape(40, 8, 3)
    unique = np.vstack([pts[:10], pts[11:]])
    np.testing.assert_allclose(np.linalg.norm(rings - unique[:, None], axis=2), 0.004,
                               rtol=1e-9)
    # on a smooth curve (a helix) the surface stays one radius from the curve
    s = np.linspace(0, 4 * np.pi, 200)
    helix = np.c_[0.2 * np.cos(s), 0.2 * np.sin(s), 0.05 * s]
    vertices, _ = tube_mesh(helix, 0.004, sides=8)
    d = np.array([distance_to_polyline(v, helix) for v in vertices])
    assert d.min() > 0.97 * 0.004 and d.max() <= 0.004 * (1 + 1e-9)
    assert tube_mesh(np.zeros((3, 3)), 0.004)[1].shape == (0, 3)  # a point: no faces


def test_fit_distance_puts_every_point_in_the_view():
    rng = np.random.default_rng(2)
    pts = rng.uniform(-1, 1, (200, 3)) * [1.0, 0.3, 0.6]
    centre = (pts.min(0) + pts.max(0)) / 2
    d = np.asarray(CAMERA_DIRECTION) / np.linalg.norm(CAMERA_DIRECTION)
    dist = fit_distance(pts, centre, d, margin=0.9)
    # project with a look-at camera at centre + dist d, Z up (what Meshcat's orbit does)
    right = np.cross([0, 0, 1], d)
    right /= np.linalg.norm(right)
    up = np.cross(d, right)
    r = pts - centre
    depth = dist - r @ d
    tan_v = np.tan(np.radians(CAMERA_FOV_DEG) / 2)
    ndc_y = (r @ up) / depth / tan_v
    ndc_x = (r @ right) / depth / (tan_v * CAMERA_MIN_ASPECT)
    assert np.all(depth > 0)
    extreme = max(np.abs(ndc_x).max(), np.abs(ndc_y).max())
    assert extreme == pytest.approx(0.9, abs=1e-9)  # fitted: the outermost point at 90 %


def test_paths_are_tubes_and_the_arm_is_coloured(tmp_path):
    arrays = motion()
    arrays["ee_desired"] = load_motion(arrays).ee_position + 0.005
    cmds = decoded(export_html(arrays, tmp_path / "m.html").read_text())
    objects = {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}
    for name in ("ee_path", "ee_desired"):
        obj = objects[f"/meshcat/qm_pin/{name}"]
        geometry = obj["geometries"][0]
        assert obj["object"]["type"] == "Mesh" and geometry["type"] == "BufferGeometry"
    vertices = np.frombuffer(objects["/meshcat/qm_pin/ee_path"]["geometries"][0]["data"]
                             ["attributes"]["position"]["array"].data, dtype=np.float32)
    ee = load_motion(arrays).ee_position
    dist = [distance_to_polyline(v, ee) for v in vertices.reshape(-1, 3)[::37]]
    assert max(dist) == pytest.approx(PATH_RADIUS, rel=1e-3)  # a tube of PATH_RADIUS
    for link, rgba in LINK_COLORS.items():
        material = objects[f"/meshcat/pinocchio/visuals/{link}"]["materials"][0]
        expect = int(round(rgba[0] * 255)) << 16 | int(round(rgba[1] * 255)) << 8 | int(
            round(rgba[2] * 255))
        assert abs(material["color"] - expect) <= 0x010101, link


def root_keys(cmds: list[dict]) -> list[dict] | None:
    for a in cmds[-1]["animations"]:
        if a["path"] == "/meshcat":
            return next(tr for tr in a["clip"]["tracks"] if tr["name"] == ".position")["keys"]
    return None


def test_follow_keys_the_orbit_centre_on_the_body(tmp_path):
    arrays = motion()
    still = decoded(export_html(arrays, tmp_path / "a.html").read_text())
    assert root_keys(still) is None  # without --follow the framing is static
    cmds = decoded(export_html(arrays, tmp_path / "f.html", follow=True).read_text())
    keys = root_keys(cmds)
    root = next(c for c in cmds if c["type"] == "set_transform" and c["path"] == "/meshcat")
    shift0 = np.array(root["matrix"]).reshape(4, 4).T[:3, 3]  # column-major
    q = arrays["q"]
    # the root is keyed at -(p_B(t) + offset), offset fixed: keys - p_B constant
    body = np.array([q[int(round(k["time"] / 30 * 100)), :3] for k in keys])
    values = np.array([k["value"] for k in keys])
    np.testing.assert_allclose(values + body, np.tile(values[0] + body[0], (len(keys), 1)),
                               atol=1e-6)
    np.testing.assert_allclose(values[0], shift0, atol=1e-9)
    assert np.linalg.norm(values[-1] - values[0]) == pytest.approx(
        np.linalg.norm(q[-1, :3] - q[0, :3]), rel=1e-6)


def test_cli_follow_writes_the_follow_page(tmp_path):
    results = tmp_path / "r.npz"
    np.savez(results, **motion())
    page = tmp_path / "f.html"
    assert cli.main(["view", str(results), "--html", str(page), "--follow"]) == 0
    assert root_keys(decoded(page.read_text())) is not None


def test_follow_needs_a_motion(capsys):
    assert cli.main(["view", "--follow", "--html", "x.html"]) == 2
    assert "--follow" in capsys.readouterr().err
