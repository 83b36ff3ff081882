"""The paper's scenario (Fig. 7) on the exact Pinocchio plant with both controller models.

What the paper's small-angle model costs: max tracking error per channel (t >= 0.1 s) of
the ``paper`` and the ``exact`` controller, open-loop X/Y as in the paper, starting on the
reference and at rest.  Writes each run's results, summary and figure under --out.

    python examples/sim_paper_both_controllers.py [--duration 5] [--t-final 7] [--out DIR]
"""

from __future__ import annotations

import argparse

from qm_pin.sim import SimConfig, save_results, simulate

CH = ("x", "y", "z", "psi", "th1", "th2")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--t-final", type=float, default=7.0)
    ap.add_argument("--out", default="examples_out/paper_scenario")
    args = ap.parse_args()
    print(f"max |error| for t >= 0.1 s (m or rad), quintics over {args.duration} s, "
          f"{args.t_final} s simulated")
    print(f"{'controller':<10} {'start':<10} " + " ".join(f"{c:>9}" for c in CH) + "  status")
    for start in ("reference", "rest"):
        for controller in ("exact", "paper"):
            res = simulate(SimConfig(controller=controller, start=start,
                                     duration=args.duration, t_final=args.t_final))
            save_results(res, f"{args.out}/{controller}_{start}", html=False)
            tr = res.summary["tracking"]
            print(f"{controller:<10} {start:<10} "
                  + " ".join(f"{tr[c]['max']:9.2e}" for c in CH)
                  + f"  {res.summary['status']}")


if __name__ == "__main__":
    main()
