"""Simulate the paper scenario, export its standalone HTML and take a screenshot of it.

Makes the picture of the README (headless Debian Chromium, no download):

    python examples/screenshot_paper.py docs/paper_scenario.png --at 3.0
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from qm_pin.sim import SimConfig, save_results, simulate
from qm_pin.viewer.browser import screenshot

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("png", help="output PNG")
parser.add_argument("--at", type=float, default=3.0, help="animation time of the picture, s")
args = parser.parse_args()

with tempfile.TemporaryDirectory() as tmp:
    result = simulate(SimConfig(scenario="paper", controller="exact"))
    paths = save_results(result, tmp)  # results.npz, summary.json, fig7, results.html
    shot = screenshot(Path(paths["html"]).resolve().as_uri(), args.png, time_s=args.at)
print(f"wrote {shot}")
