"""``qm-pin optimize``: optimal end-effector motion of the whole system (package ocp)."""

from __future__ import annotations

import argparse
import math

from ..errors import QmPinError
from ..params import TABLE_II, Params


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "optimize", help="optimal end-effector trajectory (CasADi OCP)",
        description="Solve an optimal control problem of the whole system (states q, v; "
                    "controls the four rotor thrusts and two joint torques). No options: "
                    "the canonical benchmark problem of the README.")
    p.add_argument("--problem", choices=("canonical", "demining"), default="canonical")
    p.add_argument("--target", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="end-effector target at the final time, m in I")
    p.add_argument("--orientation", nargs=3, type=float, metavar=("ROLL", "PITCH", "YAW"),
                   help="end-effector orientation at the final time, ZYX angles in degrees")
    p.add_argument("--via", nargs=4, type=float, action="append", metavar=("T", "X", "Y", "Z"),
                   help="via-point: end effector at (X, Y, Z) m at time T s (repeatable)")
    p.add_argument("--horizon", type=float, help="final time T, s (default 2)")
    p.add_argument("--knots", type=int, help="number of steps N (default 50)")
    p.add_argument("--solver", choices=("auto", "gn", "csolver", "ipopt", "fatrop"),
                   default="auto",
                   help="auto: the fast Gauss-Newton Riccati solver when it supports the "
                        "problem (control bounds only), else csolver (constrained Riccati "
                        "interior point: tilt, floors, --stationary), else IPOPT")
    p.add_argument("--step", choices=("euler", "rk4"), default="euler",
                   help="discretisation: semi-implicit Euler (as Crocoddyl's) or RK4")
    p.add_argument("--transcription", choices=("shooting", "collocation"), default="shooting")
    p.add_argument("--free-time", action="store_true", help="optimise the final time too")
    p.add_argument("--stationary", action="store_true", help="impose v_N = 0")
    p.add_argument("--hard-target", action="store_true",
                   help="reach the final end-effector target exactly (an equality "
                        "constraint instead of the weighted cost; solver csolver)")
    p.add_argument("--thrust-max", type=float, help="upper rotor thrust, N")
    p.add_argument("--tilt-max", type=float, help="largest tilt of z_B from Z, degrees")
    p.add_argument("--floor", type=float, help="lowest body height, m")
    p.add_argument("--max-iter", type=int, default=300)
    p.add_argument("--params", metavar="TOML", help="parameter file (default: Table II)")
    p.add_argument("--out", default="optimize_out", metavar="DIR",
                   help="output folder (default optimize_out)")
    p.add_argument("--no-html", action="store_true", help="skip the viewer's HTML page")
    p.add_argument("--json", metavar="FILE",
                   help="also write the summary as JSON to FILE; '-' prints it on stdout "
                        "instead of the table")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors")
    p.add_argument("--track", action="store_true",
                   help="track the optimal motion in closed loop with the paper's "
                        "controller on the Pinocchio plant and report the EE error")
    p.add_argument("--xy-feedback", nargs=2, type=float, metavar=("KP", "KD"),
                   help="with --track: outer X/Y position loop gains (paper: none)")
    other = p.add_argument_group(
        "another vehicle (Pinocchio's algorithms in CasADi, qm_pin.pincasadi; the reach "
        "problem with the canonical weights, IPOPT; builds the generator on first use)")
    other.add_argument("--urdf", metavar="FILE", help="URDF of the vehicle (free-flyer root)")
    other.add_argument("--thrusters", metavar="TOML",
                       help="its thruster layout (see qm_pin.pincasadi.thrusters."
                            "layout_from_toml)")
    other.add_argument("--ee", metavar="FRAME", help="end-effector frame of the URDF")
    other.add_argument("--vehicle", choices=("borinot",),
                       help="a vehicle of example-robot-data with a known layout")
    p.set_defaults(func=run)


def build_problem(args: argparse.Namespace):
    """The ocp.Problem described by the command-line options."""
    from dataclasses import replace

    from ocp import PROBLEMS, EndEffectorTarget, OcpError
    from ocp.problem import rotation_from_rpy_deg

    params = Params.from_toml(args.params) if args.params else TABLE_II
    if args.knots is not None and args.knots < 2:
        raise OcpError(f"--knots must be >= 2, got {args.knots}")
    if args.horizon is not None and not (math.isfinite(args.horizon) and args.horizon > 0):
        raise OcpError(f"--horizon must be a positive number of seconds, got {args.horizon}")
    pb = PROBLEMS[args.problem](knots=args.knots or 50, horizon=args.horizon or 2.0,
                                step=args.step, params=params)
    final = pb.targets[-1]
    if args.target is not None:
        final = replace(final, position=tuple(args.target))
    if args.orientation is not None:
        R = rotation_from_rpy_deg(*args.orientation)
        final = replace(final, orientation=tuple(map(tuple, R)))
    vias = tuple(EndEffectorTarget(position=(x, y, z), time=t) for t, x, y, z in args.via or ())
    bounds = pb.bounds
    if args.thrust_max is not None:
        bounds = replace(bounds, thrust_max=args.thrust_max)
    if args.tilt_max is not None:
        bounds = replace(bounds, tilt_max=math.radians(args.tilt_max))
    if args.floor is not None:
        bounds = replace(bounds, body_floor=args.floor)
    return pb.with_(targets=vias + (final,), bounds=bounds, free_time=args.free_time,
                    stationary_final=args.stationary)


def run(args: argparse.Namespace) -> int:
    from ocp.run import optimize

    if args.max_iter < 1:
        raise QmPinError(f"--max-iter must be >= 1, got {args.max_iter}")
    if args.urdf or args.thrusters or args.ee or args.vehicle:
        return run_other_vehicle(args)
    pb = build_problem(args)
    outcome = optimize(pb, args.solver, args.out, method=args.transcription,
                       max_iter=args.max_iter, html=not args.no_html,
                       hard_target=args.hard_target)
    s = outcome.solution.summary()
    paths, report = dict(outcome.paths), None
    if args.track:
        from ocp.tracking import track

        report = track(outcome.solution, args.out,
                       xy_feedback=tuple(args.xy_feedback) if args.xy_feedback else None)
        paths.update({f"track {k}": p for k, p in report.paths.items()})
    _print(args, {"problem": pb.name, **s}, paths, outcome.notes,
           None if report is None else report.as_dict(),
           None if report is None else report.text())
    if report is not None and not report.status.startswith("ok"):
        raise QmPinError(f"closed-loop tracking stopped: {report.status}")
    return 0


def _print(args: argparse.Namespace, summary: dict, paths: dict, notes=(),
           tracking: dict | None = None, tracking_text: str | None = None) -> None:
    """The short table (or the JSON with --json -, nothing with --quiet)."""
    from ..report import emit_json, optimization_table

    if args.json:
        record = summary if tracking is None else {**summary, "tracking": tracking}
        written = emit_json(record, args.json)
        if written is not None:
            paths = {**paths, "json": written}
    if args.quiet or args.json == "-":
        return
    extra = list(notes) + ([tracking_text] if tracking_text else [])
    print(optimization_table(summary, paths, extra))


_PAPER_ONLY = ("orientation", "via", "free_time", "stationary", "thrust_max", "tilt_max",
               "floor", "track", "params", "hard_target")


def run_other_vehicle(args: argparse.Namespace) -> int:
    """The reach problem on a URDF + thruster layout (or --vehicle), qm_pin.pincasadi."""
    import json
    from pathlib import Path

    import numpy as np

    from ..pincasadi import pinocchio_functions
    from ..pincasadi.reach import ReachProblem, solve_reach
    from ..pincasadi.thrusters import layout_from_toml
    from ..pincasadi.vehicles import borinot_vehicle, urdf_vehicle

    given = [f"--{n.replace('_', '-')}" for n in _PAPER_ONLY if getattr(args, n)]
    if args.problem != "canonical" or args.solver not in ("auto", "ipopt") or given:
        raise QmPinError("with --urdf/--vehicle only --target, --horizon, --knots, --max-iter "
                         f"and --out apply (got {', '.join(given) or args.problem})")
    if args.vehicle:
        veh = borinot_vehicle()
    elif not (args.urdf and args.thrusters and args.ee):
        raise QmPinError("another vehicle needs --urdf FILE, --thrusters TOML and --ee FRAME")
    else:
        funcs = pinocchio_functions(args.urdf, "free-flyer", (args.ee,))
        veh = urdf_vehicle(funcs, layout_from_toml(args.thrusters), args.ee)
    pb = ReachProblem(**{k: v for k, v in (("target", tuple(args.target or ())),
                                          ("horizon", args.horizon), ("knots", args.knots))
                         if v})
    sol = solve_reach(veh, pb, max_iter=args.max_iter)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ee = np.array([np.array(veh.ee(q)).ravel() for q in sol.Q])
    err = float(np.linalg.norm(sol.ee_final - sol.target))
    n = veh.n_thrusters
    np.savez(out / "trajectory.npz", t=sol.t, q=sol.Q, v=sol.V, thruster_force=sol.U[:, :n],
             joint_torque=sol.U[:, n:], ee_position=ee, targets=sol.target[None])
    summary = {"vehicle": sol.vehicle, "status": sol.status, "success": sol.success,
               "iterations": sol.iterations, "solve_time_s": sol.solve_time_s,
               "cost": sol.cost, "ee_final_error_m": err}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    _print(args, summary, {"trajectory": out / "trajectory.npz", "summary": out / "summary.json"})
    if not sol.success:
        raise QmPinError(f"the reach problem was not solved: IPOPT {sol.status}, end-effector "
                         f"error {err:.3g} m (results written to {out})")
    return 0
