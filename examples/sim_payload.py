"""A payload of 0-100 g at the end effector, unknown to the controller (paper scenario).

The plant is Pinocchio's model with a point mass at the ``ee`` frame; the controller keeps
the nominal model.  The compiled loop takes the payload as a runtime input (one compiled
function for all five runs; a test checks it against the Pinocchio Python loop).

    python examples/sim_payload.py [--controller exact] [--duration 5] [--t-final 7]
"""

from __future__ import annotations

import argparse

from qm_pin.sim import SimConfig, simulate

CH = ("x", "y", "z", "psi", "th1", "th2")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="exact", choices=["exact", "paper"])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--t-final", type=float, default=7.0)
    args = ap.parse_args()
    print(f"{args.controller} controller, max |error| for t >= 0.1 s (m or rad)")
    print(f"{'payload':>8} " + " ".join(f"{c:>9}" for c in CH) + f" {'max W':>7}  status")
    for grams in (0, 25, 50, 75, 100):
        res = simulate(SimConfig(controller=args.controller,
                                 payload=grams / 1000.0, duration=args.duration,
                                 t_final=args.t_final))
        tr, s = res.summary["tracking"], res.summary
        print(f"{grams:6d} g " + " ".join(f"{tr[c]['max']:9.2e}" for c in CH)
              + f" {s['max_rotor_speed']:7.1f}  {s['status']}")


if __name__ == "__main__":
    main()
