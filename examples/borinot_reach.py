"""End-effector reach on Borinot (example-robot-data's hexarotor flying arm) with Pinocchio's
own algorithms as CasADi Functions (qm_pin.pincasadi), and the same problem on the paper's
vehicle, once on those Functions and once on the hand-derived model.

    python examples/borinot_reach.py [--out DIR] [--target X Y Z] [--skip-paper]

The first run builds the C++ generator (a few minutes, once per environment; needs g++ and
``pip install cmeel-urdfdom-headers``).  Writes DIR/borinot_reach.npz (t, q (K, 9),
ee_position, ee_desired, targets, thruster_force (K-1, 6) N, joint_torque (K-1, 2) N m) and,
for the paper's vehicle, DIR/paper_reach.npz in the viewer's results contract plus its HTML
animation when qm_pin.viewer is available (the viewer draws the paper's vehicle only, so
Borinot's results get no HTML).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from qm_pin.atomic import save_npz
from qm_pin.errors import QmPinError
from qm_pin.pincasadi.reach import ReachProblem, ReachSolution, Vehicle, solve_reach
from qm_pin.pincasadi.vehicles import borinot_vehicle, hand_model_vehicle, paper_vehicle


def ee_track(veh: Vehicle, sol: ReachSolution) -> np.ndarray:
    """End-effector position p_ee_W (K, 3) along the solution, m."""
    return np.array([np.array(veh.ee(q)).ravel() for q in sol.Q])


def save(path: Path, veh: Vehicle, sol: ReachSolution, paper: bool) -> None:
    """Results npz; the paper's vehicle in the viewer's contract (thrust (K-1, 4))."""
    n = veh.n_thrusters
    data = {"t": sol.t, "q": sol.Q, "ee_position": ee_track(veh, sol),
            "ee_desired": np.tile(sol.target, (len(sol.t), 1)), "targets": sol.target[None],
            "joint_torque": sol.U[:, n:]}
    data["thrust" if paper else "thruster_force"] = sol.U[:, :n]
    save_npz(path, data)
    print(f"wrote {path}")


def export(npz: Path) -> None:
    try:
        from qm_pin.viewer import export_html
    except ImportError as exc:
        print(f"note: no HTML animation (qm_pin.viewer unavailable: {exc})")
        return
    print(f"wrote {export_html(npz, npz.with_suffix('.html'))}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results", help="output folder (default results/)")
    ap.add_argument("--target", type=float, nargs=3, default=(0.6, -0.3, 0.4),
                    metavar=("X", "Y", "Z"), help="end-effector target in the world, m")
    ap.add_argument("--skip-paper", action="store_true", help="only Borinot")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    pb = ReachProblem(target=tuple(args.target))
    try:
        veh = borinot_vehicle()
        sol = solve_reach(veh, pb)
        print(sol.summary())
        save(out / "borinot_reach.npz", veh, sol, paper=False)
        if not args.skip_paper:
            pin_veh, hand_veh = paper_vehicle(), hand_model_vehicle()
            pin_sol, hand_sol = solve_reach(pin_veh, pb), solve_reach(hand_veh, pb)
            print(pin_sol.summary())
            print(hand_sol.summary())
            gap = abs(pin_sol.cost - hand_sol.cost)
            print(f"paper vehicle: |J_pinocchio - J_hand| = {gap:.2e}")
            save(out / "paper_reach.npz", pin_veh, pin_sol, paper=True)
            export(out / "paper_reach.npz")
    except QmPinError as exc:
        print(f"borinot_reach: error: {exc}", file=sys.stderr)
        return 2
    return 0 if sol.success else 1


if __name__ == "__main__":
    sys.exit(main())
