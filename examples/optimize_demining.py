"""The demining reach (end effector on a ground point, body kept above it), with IPOPT.

    python examples/optimize_demining.py [--out DIR]

Prints the solver report, the active bounds, and the lowest body and end-effector heights
measured on the solution, and writes the results to DIR.
"""

from __future__ import annotations

import argparse

import numpy as np

from ocp import demining, solve
from ocp.results import save


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="optimize_demining_out")
    args = ap.parse_args()
    pb = demining()
    sol = solve(pb, "ipopt")
    s = sol.summary()
    b = pb.bounds
    print(f"ipopt {s['status']}, {s['iterations']} iterations, {s['solve_time_s']:.2f} s, "
          f"J = {s['cost']:.6f}, EE error {s['ee_final_error_m']:.2e} m")
    print(f"active bounds: {', '.join(s['active_bounds'])}")
    print(f"lowest body height {sol.q[:, 2].min():.4f} m (floor {b.body_floor:.2f} m); lowest "
          f"end effector {sol.ee_position()[:, 2].min():.4f} m (ground {b.ee_floor:.2f} m); "
          f"thrusts in [{sol.U[:, :4].min():.3f}, {sol.U[:, :4].max():.3f}] N "
          f"(bounds [{b.thrust_min}, {b.thrust_max}])")
    tilt = np.degrees(np.arccos(1 - 2 * (sol.q[:, 3] ** 2 + sol.q[:, 4] ** 2)))
    print(f"largest tilt {tilt.max():.2f} deg (bound {np.degrees(b.tilt_max):.0f} deg)")
    for path in save(sol, args.out).values():
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
