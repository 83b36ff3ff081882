"""The canonical problem (docs/optimisation.md), solved three ways, and Euler against RK4.

    python examples/optimize_canonical.py [--out DIR]

Prints each solver's status, iterations, time, cost and final end-effector error (the
Gauss-Newton solver, IPOPT and fatrop find the same optimum), then the distance between the
semi-implicit Euler optimum and the RK4 optimum along the end-effector path (dt = 0.04 s),
and writes the fast solver's result (trajectory.npz, summary.json, trajectory.png) to DIR.
"""

from __future__ import annotations

import argparse

import numpy as np

from ocp import canonical, solve
from ocp.results import save


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="optimize_canonical_out")
    args = ap.parse_args()
    pb = canonical()
    sols = {}
    for name in ("gn", "ipopt", "fatrop"):
        sol = solve(pb, name)
        sols[name] = sol
        s = sol.summary()
        print(f"{name:7s} {s['status']:22s} {s['iterations']:3d} it  {s['solve_time_s']:7.3f} s"
              f"  J = {s['cost']:.10f}  EE error {s['ee_final_error_m']:.2e} m  "
              f"violation {s['max_constraint_violation']:.1e}")
    rk4 = solve(canonical(step="rk4"), "ipopt")
    d = np.linalg.norm(rk4.ee_position() - sols["ipopt"].ee_position(), axis=1)
    print(f"RK4 optimum (ipopt, {rk4.status}): J = {rk4.cost():.10f}; end-effector path vs "
          f"the Euler optimum: max {d.max() * 100:.2f} cm (at t = {rk4.t[d.argmax()]:.2f} s), "
          f"final {d[-1] * 1e3:.3f} mm")
    for path in save(sols["gn"], args.out).values():
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
