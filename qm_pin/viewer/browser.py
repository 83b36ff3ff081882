"""Headless Chromium (Debian's /usr/bin/chromium, through Python playwright) for viewer pages.

Used by the browser tests and by ``examples/view_model.py --screenshot``; never downloads a
browser.  The flags below render WebGL with SwiftShader on a machine without a GPU
(``--use-gl=swiftshader`` would render a blank page).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from ..infra.atomic import atomic_path
from ..infra.errors import QmPinError

CHROMIUM = os.environ.get("QM_PIN_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]

#: JavaScript: walk viewer.scene_tree.children (never find(), which creates nodes) and
#: return {path: world matrix (16 numbers)} of every node whose path starts with a prefix.
SCENE_MATRICES_JS = """(prefixes) => {
  const out = {};
  const walk = (node, path) => {
    for (const [name, child] of Object.entries(node.children)) {
      const p = path + "/" + name;
      if (prefixes.some(x => p.startsWith(x))) {
        child.object.updateMatrixWorld(true);
        out[p] = Array.from(child.object.matrixWorld.elements);
      }
      walk(child, p);
    }
  };
  walk(window.viewer.scene_tree, "");
  return out;
}"""


#: JavaScript: the share of the picture (0..1) covered by the bounding box, in the picture,
#: of the scene node at ``path`` as the page's own camera sees it: every vertex of every mesh
#: and line under the node is taken to the world (matrixWorld) and projected with
#: ``viewer.camera`` after an orbit-controls update; the box of the projections (normalised
#: device coordinates, -1..1) is clipped to the view.  Vertices behind the camera count as
#: off the picture.
PROJECTED_SHARE_JS = """(path) => {
  let node = window.viewer.scene_tree;
  for (const name of path.split("/").filter(x => x)) {
    node = node.children[name];
    if (node === undefined) return null;
  }
  const THREE = MeshCat.THREE;
  viewer.render();
  const camera = viewer.camera;
  camera.updateMatrixWorld(true);
  node.object.updateMatrixWorld(true);
  let lo = [Infinity, Infinity], hi = [-Infinity, -Infinity], n = 0, behind = 0;
  const v = new THREE.Vector3();
  node.object.traverse(obj => {
    if (!obj.visible || !obj.geometry || !obj.geometry.attributes.position) return;
    const pos = obj.geometry.attributes.position;
    for (let i = 0; i < pos.count; i++) {
      v.fromBufferAttribute(pos, i).applyMatrix4(obj.matrixWorld);
      const c = v.clone().applyMatrix4(camera.matrixWorldInverse);
      if (c.z >= 0) { behind++; continue; }
      v.project(camera);
      lo = [Math.min(lo[0], v.x), Math.min(lo[1], v.y)];
      hi = [Math.max(hi[0], v.x), Math.max(hi[1], v.y)];
      n++;
    }
  });
  const clip = x => Math.max(-1, Math.min(1, x));
  const w = clip(hi[0]) - clip(lo[0]), h = clip(hi[1]) - clip(lo[1]);
  return {share: n ? Math.max(0, w) * Math.max(0, h) / 4 : 0, ndc_min: lo, ndc_max: hi,
          vertices: n, behind: behind};
}"""


def chromium_available() -> bool:
    """True if the Chromium binary exists and is executable."""
    return os.access(CHROMIUM, os.X_OK) or shutil.which(CHROMIUM) is not None


@contextlib.contextmanager
def chromium_page(width: int = 1024, height: int = 768) -> Iterator:
    """A playwright page in a fresh headless Chromium profile (closed on exit)."""
    if not chromium_available():
        raise QmPinError(f"no Chromium at {CHROMIUM}: apt-get install chromium "
                         "(or set QM_PIN_CHROMIUM)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise QmPinError("playwright is not installed: pip install playwright "
                         "(no browser download is needed)") from None
    with tempfile.TemporaryDirectory(prefix="qm-pin-chromium-") as profile, \
            sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
            viewport={"width": width, "height": height})
        try:
            yield context.pages[0] if context.pages else context.new_page()
        finally:
            context.close()


def wait_for_scene(page, node: str = "/meshcat/pinocchio/visuals", timeout_ms: int = 15000
                   ) -> None:
    """Wait for the WebGL canvas and for ``node`` (a scene path) to exist in the scene tree."""
    page.wait_for_selector("canvas", timeout=timeout_ms)
    page.wait_for_function(
        """(path) => {
          if (!window.viewer) return false;
          let node = window.viewer.scene_tree;
          for (const name of path.split("/").filter(x => x)) {
            node = node.children[name];
            if (node === undefined) return false;
          }
          return Object.keys(node.children).length > 0;
        }""", arg=node, timeout=timeout_ms)
    if page.evaluate("() => window.qm_pin_ready !== undefined"):
        page.evaluate("() => window.qm_pin_ready")


def scene_matrices(page, prefixes: list[str]) -> dict[str, list[float]]:
    """World matrices (column-major, 16 numbers) of scene nodes under ``prefixes``."""
    return page.evaluate(SCENE_MATRICES_JS, prefixes)


def projected_share(page, node: str = "/meshcat/pinocchio/visuals") -> dict:
    """Share of the picture covered by the projected bounding box of ``node`` (see
    :data:`PROJECTED_SHARE_JS`): ``{"share", "ndc_min", "ndc_max", "vertices", "behind"}``,
    the box in normalised device coordinates (-1..1 across the picture, y up)."""
    found = page.evaluate(PROJECTED_SHARE_JS, node)
    if found is None:
        raise QmPinError(f"no node {node} in the page's scene")
    return found


def seek(page, time_s: float) -> None:
    """Pause Meshcat's animation and move it to playback time ``time_s`` (s)."""
    page.evaluate("(t) => { viewer.animator.pause(); viewer.animator.seek(t); "
                  "viewer.render(); }", time_s)


def screenshot(url: str, png_path: str | Path, time_s: float | None = None,
               width: int = 1024, height: int = 768) -> Path:
    """Open ``url`` (file:// or http://), optionally seek the animation, save a PNG."""
    png_path = Path(png_path)
    with chromium_page(width, height) as page:
        page.goto(url)
        wait_for_scene(page)
        if time_s is not None:
            seek(page, time_s)
        page.wait_for_timeout(500)
        with atomic_path(png_path) as tmp:  # qm_pin.infra.atomic: never a half-written PNG
            page.screenshot(path=str(tmp), type="png")
    return png_path
