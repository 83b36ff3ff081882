"""View the quadrotor with its arm in the browser, or make the screenshot docs/viewer.png.

    python examples/view_model.py                      # live viewer of a demo motion
    python examples/view_model.py --html demo.html     # standalone page, plays offline
    python examples/view_model.py --screenshot docs/viewer.png   # needs /usr/bin/chromium

The demo motion is synthetic (no simulator needed): the body rises 0.2 m and yaws while
the arm swings (th1) and bends (th2); the desired end-effector path is the actual one
lifted 3 cm, with a target marker at its end.  All positions in the inertial frame I, m.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from qm_pin.viewer import export_html, load_motion, show_motion, start_live
from qm_pin.viewer.browser import screenshot

DURATION = 4.0  # s


def demo_motion(rate: float = 200.0) -> dict[str, np.ndarray]:
    """Arrays of a results file (t s, q Pinocchio, thrust N, ee_desired and targets in I, m)."""
    t = np.arange(0.0, DURATION + 1e-9, 1.0 / rate)
    s = t / DURATION
    q = np.zeros((len(t), 9))
    q[:, 0] = 0.3 * s
    q[:, 2] = 0.8 + 0.2 * s
    yaw = 0.6 * s
    q[:, 5], q[:, 6] = np.sin(yaw / 2), np.cos(yaw / 2)
    q[:, 7] = 0.9 * np.sin(np.pi * s)
    q[:, 8] = 0.9 * s
    hover = 0.606 * 9.81 / 4
    thrust = hover * (1 + 0.15 * np.sin(2 * np.pi * s[:, None] + np.arange(4) * np.pi / 2))
    arrays = {"t": t, "q": q, "thrust": thrust}
    ee = load_motion(arrays).ee_position
    arrays["ee_desired"] = ee + np.array([0.0, 0.0, 0.03])
    arrays["targets"] = ee[-1:] + np.array([0.0, 0.0, 0.03])
    return arrays


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--html", metavar="FILE", help="write a standalone HTML file")
    parser.add_argument("--screenshot", metavar="PNG", help="save a screenshot (Chromium)")
    parser.add_argument("--at", type=float, default=0.4,
                        help="animation time of the screenshot, s (default: %(default)s)")
    args = parser.parse_args(argv)
    arrays = demo_motion()
    if args.html or args.screenshot:
        html = Path(args.html or Path(args.screenshot).with_suffix(".html"))
        export_html(arrays, html)
        print(f"wrote {html}")
        if args.screenshot:
            png = screenshot(html.resolve().as_uri(), args.screenshot, time_s=args.at)
            print(f"wrote {png}")
            if not args.html:
                html.unlink()
        return 0
    server, vis = start_live()
    try:
        show_motion(vis, arrays)
        print(f"viewer at {server.web_url}  (Ctrl-C to stop)")
        while server.process.poll() is None:
            time.sleep(0.3)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
