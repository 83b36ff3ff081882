"""Simulate the paper scenario, export its standalone HTML and take a screenshot of it.

Makes the picture of the README (headless Debian Chromium, no download):

    python examples/screenshot_paper.py docs/paper_scenario.png --at 3.0 --follow

``--follow`` exports the page with the camera following the vehicle (as
``qm-pin view results.npz --html FILE --follow``); without it, the page ``qm-pin simulate``
writes (the camera framing the robot and both paths).  The script prints the share of the
picture that the robot's projected bounding box covers, measured in the page.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from qm_pin.sim import SimConfig, save_results, simulate
from qm_pin.viewer import export_html
from qm_pin.viewer.browser import chromium_page, projected_share, seek, wait_for_scene

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("png", help="output PNG")
parser.add_argument("--at", type=float, default=3.0, help="animation time of the picture, s")
parser.add_argument("--follow", action="store_true", help="the camera follows the vehicle")
parser.add_argument("--size", type=int, nargs=2, default=(1024, 768), metavar=("W", "H"))
args = parser.parse_args()

png = Path(args.png)
png.parent.mkdir(parents=True, exist_ok=True)
with tempfile.TemporaryDirectory() as tmp:
    result = simulate(SimConfig(scenario="paper", controller="exact"))
    paths = save_results(result, tmp)  # results.npz, summary.json, fig7, results.html
    html = Path(paths["html"])
    if args.follow:
        html = export_html(paths["results"], Path(tmp) / "follow.html", follow=True)
    with chromium_page(*args.size) as page:
        page.goto(html.resolve().as_uri())
        wait_for_scene(page)
        seek(page, args.at)
        page.wait_for_timeout(500)
        share = projected_share(page)["share"]
        page.screenshot(path=str(png))
print(f"wrote {png} (robot's projected bounding box: {100 * share:.1f} % of the picture "
      f"at t = {args.at:g} s)")
