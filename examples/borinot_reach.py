"""End-effector reach on Borinot (example-robot-data's hexarotor flying arm) and on the paper's
vehicle, through the one OCP layer of ``ocp`` (qm_pin.model.multibody's rigid-body algorithms in
CasADi for the URDFs).

    python examples/borinot_reach.py [--out DIR] [--target X Y Z] [--solver gn|ipopt] [--skip-paper]

Writes DIR/borinot/ and,
unless --skip-paper, DIR/paper_urdf/ and DIR/paper_hand/ (trajectory.npz, summary.json,
trajectory.png) and prints the costs: on the paper's vehicle the URDF model and the
hand-derived model give the same optimum.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ocp import canonical, solve
from ocp.results import save
from ocp.vehicles import from_files, vehicle_named
from qm_pin.infra.errors import QmPinError

ROOT = Path(__file__).resolve().parents[1]


def run(name: str, model: tuple, target, solver: str, out: Path) -> float:
    vehicle, actuation = model
    pb = canonical(target=target, vehicle=vehicle, actuation=actuation)
    sol = solve(pb, solver)
    s = sol.summary()
    print(f"{name}: {s['solver']} {s['status']}, {s['iterations']} iterations, "
          f"J = {s['cost']:.9g}, end-effector error {s['ee_final_error_m']:.2e} m")
    for path in save(sol, out / name).values():
        print(f"wrote {path}")
    return s["cost"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results", help="output folder (default results/)")
    ap.add_argument("--target", type=float, nargs=3, default=(0.6, -0.3, 0.4),
                    metavar=("X", "Y", "Z"), help="end-effector target in the world, m")
    ap.add_argument("--solver", choices=("gn", "ipopt"), default="gn")
    ap.add_argument("--skip-paper", action="store_true", help="only Borinot")
    args = ap.parse_args(argv)
    out = Path(args.out)
    try:
        run("borinot", vehicle_named("borinot"), args.target, args.solver, out)
        if not args.skip_paper:
            urdf = from_files(ROOT / "urdf" / "qm_pin.urdf",
                              ROOT / "examples" / "paper_thrusters.toml", "ee")
            J_urdf = run("paper_urdf", urdf, args.target, args.solver, out)
            J_hand = run("paper_hand", vehicle_named("paper"), args.target, args.solver, out)
            print(f"paper vehicle: |J_urdf - J_hand| = {abs(J_urdf - J_hand):.2e}")
    except QmPinError as exc:
        print(f"borinot_reach: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
