"""``qm-pin optimize``: optimal end-effector motion of the whole system (package ocp)."""

from __future__ import annotations

import argparse
import math

from ..infra.checks import (MAX_HORIZON, MAX_KNOTS, MAX_LENGTH, arg_float, as_option,
                            integer, number, output_dir)
from ..infra.errors import InputError, QmPinError, RunFailed
from ..model.params import TABLE_II, Params
from . import options as O

#: Iterations of one solve (ocp.solvers.DEFAULT_MAX_ITER, not imported here: ocp takes a
#: second to import; tests/test_cli_options.py checks that they agree).
DEFAULT_MAX_ITER = 300


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "optimize", help="optimal end-effector trajectory (CasADi OCP)",
        description="Solve an optimal control problem of the whole system (states q, v;\n"
                    "controls the four rotor thrusts and two joint torques). No options:\n"
                    "the canonical benchmark problem of the README.")
    O.add(p, "--problem", default="canonical")
    O.add(p, "--target", detail="reached at the final time", default_text="the problem's")
    p.add_argument("--orientation", nargs=3, type=arg_float(), metavar=("ROLL", "PITCH", "YAW"),
                   help="end-effector orientation at the final time, ZYX angles in degrees "
                        "(default: free)")
    p.add_argument("--via", nargs=4, type=arg_float(), action="append",
                   metavar=("T", "X", "Y", "Z"),
                   help="via-point: end effector at (X, Y, Z) m at time T s (repeatable) "
                        "(default: none)")
    O.add(p, "--horizon", default_text="2")
    O.add(p, "--knots", default_text="50")
    p.add_argument("--solver", choices=("auto", "gn", "csolver", "ipopt", "fatrop"),
                   default="auto",
                   help="auto: the fast Gauss-Newton Riccati solver when the problem has "
                        "no tilt, floor or --stationary (handing over to csolver if it ends "
                        "on a thrust or torque bound), else csolver (constrained Riccati "
                        "interior point, any vehicle), IPOPT for collocation or --free-time")
    O.add(p, "--step", default="euler", detail="the discretisation of the problem")
    p.add_argument("--transcription", choices=("shooting", "collocation"), default="shooting",
                   help="multiple shooting or direct collocation")
    p.add_argument("--free-time", action="store_true", help="optimise the final time too")
    p.add_argument("--stationary", action="store_true", help="impose v_N = 0")
    p.add_argument("--hard-target", action="store_true",
                   help="reach the final end-effector target exactly (an equality "
                        "constraint instead of the weighted cost; solver csolver)")
    p.add_argument("--thrust-max", type=arg_float(),
                   help="upper rotor thrust, N (default: the problem's)")
    p.add_argument("--tilt-max", type=arg_float(),
                   help="largest tilt of z_B from Z, degrees (default: the problem's)")
    p.add_argument("--floor", type=arg_float(),
                   help="lowest body height, m (default: the problem's)")
    p.add_argument("--ee-floor", type=arg_float(),
                   help="lowest end-effector height, m (default: the problem's)")
    O.add(p, "--max-iter", default=DEFAULT_MAX_ITER)
    O.add(p, "--params", detail="not with --urdf or --vehicle", default_text="Table II")
    O.add(p, "--out", default="optimize_out", detail="a folder")
    O.add(p, "--no-html")
    O.add(p, "--json", default_text="none")
    O.add(p, "--quiet")
    p.add_argument("--track", nargs="?", const="fl", choices=("fl", "mpc"),
                   help="track the optimal motion in closed loop on the Pinocchio plant and "
                        "report the EE error: 'fl' (alone: --track) the paper's controller "
                        "(its files in OUT/track), 'mpc' the model-predictive controller of "
                        "qm-pin mpc with its defaults (in OUT/track_mpc) (default: no "
                        "tracking)")
    O.add(p, "--xy-feedback", detail="with --track fl", default_text="none, open loop as in "
          "the paper")
    O.add_vehicle(p, "the vehicle (default: the paper's quadrotor on its hand-derived model); "
                  "every option above applies to every vehicle (its rigid-body dynamics in "
                  "CasADi by qm_pin.model.multibody)")
    p.set_defaults(func=run)


def build_vehicle(args: argparse.Namespace, params: Params):
    """(vehicle, actuation) chosen by --vehicle or --urdf/--thrusters/--ee, else None."""
    if O.other_vehicle(args) and args.track:
        raise QmPinError("--track needs the paper's vehicle (its controller and plant); "
                         "drop --urdf/--vehicle or --track")
    return O.chosen_vehicle(args)


def build_problem(args: argparse.Namespace):
    """The ocp.Problem described by the command-line options."""

    params = Params.from_toml(args.params) if args.params else TABLE_II
    if args.tilt_max is not None:
        number("--tilt-max", args.tilt_max, 0.0, 180.0, lo_open=True, unit="degrees")
    if args.thrust_max is not None:
        number("--thrust-max", args.thrust_max, 0.0, 1e3, lo_open=True, unit="N")
    if args.floor is not None:
        number("--floor", args.floor, -1e3, 1e3, unit="m")
    if args.ee_floor is not None:
        number("--ee-floor", args.ee_floor, -1e3, 1e3, unit="m")
    # positions before the vehicle is built (a URDF vehicle's build can take minutes)
    for axis, value in zip("XYZ", args.target or ()):
        number(f"--target {axis}", value, -MAX_LENGTH, MAX_LENGTH, unit="m")
    for via in args.via or ():
        number("--via T", via[0], 0.0, MAX_HORIZON, lo_open=True, unit="s")
        for axis, value in zip("XYZ", via[1:]):
            number(f"--via {axis}", value, -MAX_LENGTH, MAX_LENGTH, unit="m")
    if args.knots is not None:
        integer("--knots", args.knots, 2, MAX_KNOTS)
    if args.horizon is not None:
        number("--horizon", args.horizon, 0.0, MAX_HORIZON, lo_open=True, unit="s")
    chosen = build_vehicle(args, params)   # after every check: a URDF vehicle takes minutes
    model = {} if chosen is None else {"vehicle": chosen[0], "actuation": chosen[1]}
    try:
        return _problem(args, params, model)
    except InputError as exc:
        raise as_option(exc) from None


def _problem(args: argparse.Namespace, params: Params, model: dict):
    from dataclasses import replace

    from ocp import PROBLEMS, EndEffectorTarget
    from ocp.problem import rotation_from_rpy_deg

    pb = PROBLEMS[args.problem](knots=args.knots or 50, horizon=args.horizon or 2.0,
                                step=args.step, params=params, **model)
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
    if args.ee_floor is not None:
        bounds = replace(bounds, ee_floor=args.ee_floor)
    return pb.with_(targets=vias + (final,), bounds=bounds, free_time=args.free_time,
                    stationary_final=args.stationary)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ocp.run import MAX_ITER, optimize

    from ..infra.atomic import OutputSet
    from ..infra.report import emit_json
    from ..infra.status import OK, failure_text

    if not 1 <= args.max_iter <= MAX_ITER:
        raise QmPinError(f"--max-iter must be >= 1 and <= {MAX_ITER}, got {args.max_iter}")
    output_dir("--out", args.out)
    if args.xy_feedback is not None and not args.track:
        raise QmPinError("--xy-feedback is a gain of the closed-loop tracking: it needs "
                         "--track")
    if args.xy_feedback is not None:
        for value, what in zip(args.xy_feedback, ("KP", "KD")):
            number(f"--xy-feedback {what}", value, 0.0, 1e4)
    if args.solver == "gn" and args.transcription != "shooting":
        raise QmPinError("--solver gn is a shooting method: it cannot run --transcription "
                         "collocation (use --solver ipopt or fatrop)")
    if args.track == "mpc" and args.xy_feedback is not None:
        raise QmPinError("--xy-feedback is a gain of the paper's controller: it needs "
                         "--track fl")
    pb = build_problem(args)
    label = pb.name if pb.vehicle.params is not None else f"{pb.name} ({pb.vehicle.name})"
    json_file = args.json if args.json and args.json != "-" else None
    # one commit for the trajectory, its closed-loop runs and the --json file (a failed
    # solve raises after it wrote its partial files: the set still commits them)
    with OutputSet(args.out, files=(json_file,) if json_file else ()):
        outcome = optimize(pb, args.solver, args.out, method=args.transcription,
                           max_iter=args.max_iter, html=not args.no_html,
                           hard_target=args.hard_target)
        s = outcome.solution.summary()
        paths, report = dict(outcome.paths), None
        if args.track == "mpc":
            report = _track_mpc(outcome.solution, args.out)
            paths.update({f"track {k}": p for k, p in report.paths.items()})
        elif args.track:
            from ocp.tracking import track

            report = track(outcome.solution, args.out,
                           xy_feedback=tuple(args.xy_feedback) if args.xy_feedback else None)
            paths.update({f"track {k}": p for k, p in report.paths.items()})
        record = {"problem": label, **s}
        if report is not None:
            record["tracking"] = report.as_dict()
        if json_file:
            paths["json"] = emit_json(record, json_file)
    _print(args, {"problem": label, **s}, paths, outcome.notes,
           None if report is None else report.as_dict(),
           None if report is None else report.text())
    if report is not None and report.status != OK:
        where = Path(args.out) / ("track_mpc" if args.track == "mpc" else "track")
        raise RunFailed(f"closed-loop tracking {failure_text(report.status, report.reason)} "
                        f"(results in {where})")
    return 0


def track_mpc_config():
    """The MPC options of ``--track mpc``: qm-pin mpc's defaults."""
    from ocp.mpc import MpcConfig

    return MpcConfig()


def _track_mpc(sol, out_dir):
    """The MPC of :mod:`ocp.mpc` tracking ``sol`` on the nominal plant (OUT/track_mpc)."""
    from pathlib import Path

    from ocp.mpc import run_mpc
    from ocp.mpc.outputs import save_results
    from ocp.tracking import TrackingReport

    result = run_mpc(sol, config=track_mpc_config())
    e = result.summary["ee_error_m"]
    report = TrackingReport(result.summary["status"], e["max"], e["rms"], e["final"],
                            reason=result.summary["status_reason"])
    report.paths = save_results(result, Path(out_dir) / "track_mpc", html=False)
    return report


def _print(args: argparse.Namespace, summary: dict, paths: dict, notes=(),
           tracking: dict | None = None, tracking_text: str | None = None) -> None:
    """The short table (or the JSON with --json -, nothing with --quiet)."""
    from ..infra.report import emit_json, optimization_table

    if args.json == "-":
        emit_json(summary if tracking is None else {**summary, "tracking": tracking}, "-")
    if args.quiet or args.json == "-":
        return
    extra = list(notes) + ([tracking_text] if tracking_text else [])
    print(optimization_table(summary, paths, extra))
