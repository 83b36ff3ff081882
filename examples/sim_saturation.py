"""Rotor-speed saturation: the paper scenario at several speeds, limits off and on.

With W in [0, W_max] (Params.W_max = 352.1 rad/s, 3.7 N per rotor) a faster quintic
demands more than the rotors give; the summary counts the time spent saturated.

    python examples/sim_saturation.py [--controller exact] [--w-max 352.1]
"""

from __future__ import annotations

import argparse

from qm_pin.model.params import TABLE_II
from qm_pin.sim import SimConfig, simulate

CH = ("x", "y", "z", "psi", "th1", "th2")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="exact", choices=["exact", "paper"])
    ap.add_argument("--w-max", type=float, nargs="+", default=[TABLE_II.W_max, 240.0],
                    help="rotor speed limits to try, rad/s (hover needs ~223)")
    args = ap.parse_args()
    print(f"{args.controller} controller, max |error| for t >= 0.1 s (m or rad)")
    print(f"{'W_max':>6} {'T (s)':>6} {'sat':>4} " + " ".join(f"{c:>9}" for c in CH)
          + f" {'max W':>7} {'sat (s)':>8}  status")
    for w_max, duration, sat in ((w, d, s) for w in args.w_max for d in (5.0, 2.0)
                                 for s in (False, True)):
        params = TABLE_II.replace(W_max=w_max)
        res = simulate(SimConfig(controller=args.controller, duration=duration,
                                 t_final=duration + 2.0, saturation=sat, params=params))
        tr, s = res.summary["tracking"], res.summary
        errs = " ".join(f"{tr[c]['max']:9.2e}" if tr[c]["max"] is not None else
                        f"{'-':>9}" for c in CH)
        print(f"{w_max:6.1f} {duration:6.1f} {'on' if sat else 'off':>4} {errs} "
              f"{s['max_rotor_speed'] or 0:7.1f} {s['saturated_time_s']:8.3f}  "
              f"{s['status']}")


if __name__ == "__main__":
    main()
