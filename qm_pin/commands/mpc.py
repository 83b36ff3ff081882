"""``qm-pin mpc``: model-predictive control in closed loop on the Pinocchio plant (package ocp.mpc).

The reference: an optimum of ``--problem canonical|demining`` (solved first), a
``--trajectory trajectory.npz`` of ``qm-pin optimize``, or an end-effector ``--target X Y Z``
alone (regulation).  ``--params`` is the controller's model, and the plant's unless
``--plant-params``.  Plant errors unknown to the controller: ``--plant-params``,
``--mass-scale``, ``--inertia-scale``, ``--payload``, ``--b-scale``, ``--motor-lag``,
``--no-saturation``; measurement noise ``--noise``.  Writes results.npz, summary.json,
mpc.png/.svg and results.html to ``--out`` as one set with the ``--json`` file; an episode
that diverged, saturated or did not track (docs/reliability.md, "Run status") writes its
results under their own names and exits 3.  ``--compare-fl`` runs the paper's controller on
the same reference and plant errors too and prints a table (also in summary.json under
"comparison").

The vehicle: the paper's quadrotor, or ``--vehicle borinot``, or ``--urdf FILE --thrusters
TOML --ee FRAME`` (as ``qm-pin optimize``): the controller's model is the vehicle's
(:mod:`qm_pin.model.multibody` for a URDF) and the plant is built from the same URDF and thruster
file (Pinocchio's pin.aba, RK4, rotor lag and saturation per thruster: ocp.mpc.plant).  The
paper's quintics, ``--compare-fl`` and ``--plant-params`` are the paper's vehicle's.
"""

from __future__ import annotations

import argparse

from ..infra.checks import MAX_LENGTH, arg_float, arg_int, as_option, number, output_dir
from ..infra.errors import InputError, QmPinError, RunFailed
from . import options as O


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mpc", help="model-predictive control in closed loop (plant, model "
                                   "error, real-time statistics)",
                       description=__doc__)
    ref = p.add_argument_group("reference (default: the canonical optimum)")
    O.add(ref, "--problem", default="canonical",
          detail="its optimum is the reference, and the MPC keeps its bounds (tilt, floors)")
    ref.add_argument("--trajectory", metavar="NPZ",
                     help="track this trajectory.npz of qm-pin optimize instead of solving "
                          "(default: solve --problem)")
    O.add(ref, "--target", detail="regulation: the end effector held there from the start, "
          "no motion reference", default_text="none")
    ref.add_argument("--quintics", action="store_true",
                     help="the paper's scenario: X, Y, Z, psi, th1, th2 along their quintics "
                          "over 5 s (body level), the end effector where they put it")
    mpc = p.add_argument_group("controller")
    mpc.add_argument("--period", type=arg_float(), default=0.01, help="control period, s")
    horizon = mpc.add_argument("--prediction-horizon", type=arg_float(), default=0.5,
                               metavar="S", help="prediction horizon, s")
    knots = mpc.add_argument("--prediction-knots", type=arg_int(), default=25, metavar="N",
                             help="knots of the prediction horizon")
    mpc.add_argument("--iterations", type=arg_int(), default=1,
                     help="Gauss-Newton iterations per control step")
    O.add(mpc, "--step", default="rk4", detail="of the prediction model")
    mpc.add_argument("--fine-knots", type=arg_int(), default=6,
                     help="with --step rk4: RK4 on the first knots, semi-implicit Euler on "
                          "the rest (0: RK4 on all)")
    mpc.add_argument("--estimator-gain", type=arg_float(), default=0.3,
                     help="disturbance estimate: fraction of the prediction error per period "
                          "(0: off)")
    mpc.add_argument("--ee-weight", type=arg_float(),
                     help="end-effector weight per knot along a motion, 1/m^2 (x10 at the "
                          "last knot; 1e4 while holding a point); 1e4 is more robust to an "
                          "unmodelled motor lag (docs/mpc.md) (default: 1e5 for the paper's "
                          "vehicle, 1e6 for a URDF vehicle, with its thrust weight 0.1)")
    mpc.add_argument("--control-box", choices=("actuator", "problem"), default="actuator",
                     help="thrust/torque limits: the actuators' own, or the problem's bounds")
    t_final = O.add(mpc, "--t-final", default_text="the reference's end + --hold")
    mpc.add_argument("--hold", type=arg_float(), default=1.0,
                     help="time after the reference's end, s")
    for old, new in (("--horizon", horizon), ("--knots", knots), ("--duration", t_final)):
        O.add_alias(mpc, "mpc", old, new)
    O.add(mpc, "--params", detail="the controller's model and, without --plant-params, the "
          "plant", default_text="Table II")
    plant = p.add_argument_group("plant errors, unknown to the controller")
    O.add(plant, "--plant-params", detail="before the scales below",
          default_text="the same as --params")
    plant.add_argument("--mass-scale", type=arg_float(), default=1.0,
                       help="every mass of the plant times this")
    plant.add_argument("--inertia-scale", type=arg_float(), default=1.0,
                       help="every inertia of the plant times this")
    O.add(plant, "--payload", default=0.0)
    plant.add_argument("--b-scale", type=arg_float(), default=1.0,
                       help="rotor thrust constant b times this")
    O.add(plant, "--motor-lag", default_text="no lag")
    O.add(plant, "--saturation", default=True)
    plant.add_argument("--noise", nargs=4, type=arg_float(), metavar=("POS", "ATT", "JOINT",
                                                                     "VEL"),
                       help="measurement noise std: m, rad, rad, m/s and rad/s "
                            "(default: no noise)")
    O.add(plant, "--seed", default=0, detail="of the measurement noise")
    p.add_argument("--compare-fl", action="store_true",
                   help="also run the paper's FL controller on the same reference and plant")
    O.add_vehicle(p, "the vehicle (default: the paper's quadrotor on its hand-derived model)")
    O.add(p, "--out", default="mpc_out", detail="a folder")
    O.add(p, "--no-html")
    O.add(p, "--json", default_text="none")
    O.add(p, "--quiet")
    p.set_defaults(func=run)


#: MpcConfig's fields as the options of qm-pin mpc name them (in its one-line errors).
_OPTION_NAMES = {"horizon": "--prediction-horizon", "knots": "--prediction-knots",
                 "duration": "--t-final"}


def _params(args):
    """The controller's model (--params), also the plant's without --plant-params."""
    from ..model.params import TABLE_II, Params

    return Params.from_toml(args.params) if args.params else TABLE_II


def _config(args, vehicle=None):
    """(MpcConfig, PlantError, Noise) of the options; ``vehicle`` (None: the paper's) sets
    the default weights (ocp.mpc.MpcWeights.for_vehicle)."""
    from dataclasses import replace

    from ocp.mpc import MpcConfig, MpcWeights, Noise, PlantError

    from ..model.params import Params

    base = Params.from_toml(args.plant_params) if args.plant_params else None
    try:
        weights = MpcWeights() if vehicle is None else MpcWeights.for_vehicle(vehicle)
        if args.ee_weight is not None:
            weights = replace(weights, ee=args.ee_weight, ee_terminal=10 * args.ee_weight)
        cfg = MpcConfig(weights=weights, period=args.period, horizon=args.prediction_horizon,
                        knots=args.prediction_knots, iterations=args.iterations,
                        step=args.step, duration=args.t_final,
                        fine_knots=args.fine_knots or None,
                        hold=args.hold, estimator_gain=args.estimator_gain,
                        control_box=args.control_box)
        err = PlantError(base=base, mass_scale=args.mass_scale, inertia_scale=args.inertia_scale,
                         payload=args.payload, b_scale=args.b_scale,
                         motor_lag=args.motor_lag, saturation=args.saturation)
        n = args.noise or (0.0, 0.0, 0.0, 0.0)
        noise = Noise(position=n[0], attitude=n[1], joints=n[2], velocity=n[3],
                      seed=args.seed)
    except InputError as exc:
        raise as_option(exc, _OPTION_NAMES) from None
    return cfg, err, noise


def run(args: argparse.Namespace) -> int:
    from ocp import PROBLEMS
    from ocp.mpc import load_trajectory, run_mpc

    output_dir("--out", args.out)
    if sum((args.target is not None, bool(args.trajectory), args.quintics)) > 1:
        raise QmPinError("give one of --trajectory, --target and --quintics")
    if args.compare_fl and (args.target is not None or args.quintics):
        raise QmPinError("--compare-fl needs an optimal trajectory (not --target or "
                         "--quintics; qm-pin simulate runs the paper's controller on the "
                         "quintics)")
    if O.other_vehicle(args):
        for flag, given in (("--quintics", args.quintics), ("--compare-fl", args.compare_fl),
                            ("--plant-params", args.plant_params)):
            if given:
                raise QmPinError(f"{flag} is the paper's vehicle's: drop it or "
                                 f"--vehicle/--urdf")
    for axis, value in zip("XYZ", args.target or ()):
        number(f"--target {axis}", value, -MAX_LENGTH, MAX_LENGTH, unit="m")
    chosen = O.chosen_vehicle(args)     # read and checked, nothing built yet
    params = _params(args)
    cfg, err, noise = _config(args, None if chosen is None else chosen[0])
    model = {} if chosen is None else {"vehicle": chosen[0], "actuation": chosen[1]}
    pb = PROBLEMS[args.problem](params=params, **model)
    if args.target is not None:     # refused as the problem's target would be (workspace)
        from ocp import EndEffectorTarget

        pb.with_(targets=(EndEffectorTarget(tuple(args.target)),))
    sol = None
    if args.quintics:
        from ocp.mpc.reference import QuinticReference

        reference = QuinticReference(pb)
    elif args.target is not None:
        reference = tuple(args.target)
    elif args.trajectory:
        reference = load_trajectory(args.trajectory, pb)
    else:
        sol = solve_reference(pb)
        reference = sol
    result = run_mpc(reference, problem=pb, config=cfg, plant_error=err, noise=noise)
    extra, fl_curve, table_text = {}, None, None
    if args.compare_fl:
        from ocp.mpc.compare import comparison_rows, comparison_table, run_fl

        if sol is None:
            sol = reference_solution(reference, pb)
        fl = run_fl(sol, err)
        rows = comparison_rows(result.summary, fl)
        extra["comparison"] = rows
        fl_curve = {"t": fl["t"], "err": fl["err"]}
        table_text = comparison_table(rows)
    from ocp.mpc.outputs import save_results

    from ..infra.atomic import OutputSet
    from ..infra.report import emit_json
    from ..infra.status import OK, failure_text

    summary = {**result.summary, **extra}
    json_file = args.json if args.json and args.json != "-" else None
    with OutputSet(args.out, files=(json_file,) if json_file else ()):  # one commit
        paths = save_results(result, args.out, html=not args.no_html, fl=fl_curve,
                             extra=extra)
        if json_file:
            paths = {**paths, "json": emit_json(summary, json_file)}
    _print(args, summary, paths, table_text)
    s = result.summary
    if s["status"] != OK:
        raise RunFailed(f"the MPC episode {failure_text(s['status'], s['status_reason'])} "
                        f"(results in {paths['results']})")
    return 0


def solve_reference(pb):
    """The optimum of ``pb`` (solver auto, as qm-pin optimize); QmPinError if not reached."""
    from ocp import solve

    sol = solve(pb, "auto")
    if not sol.success:
        raise QmPinError(f"the reference optimum of problem '{pb.name}' was not found "
                         f"({sol.status})")
    return sol


def reference_solution(reference, pb):
    """An ocp Solution of a loaded trajectory (for the FL comparison)."""
    from ocp.results import Solution

    n = len(reference.U)
    return Solution(problem=pb.with_(knots=n, horizon=reference.t_end), X=reference.X,
                    U=reference.U, horizon=reference.t_end, solver="file", status="loaded",
                    success=True, iterations=0, solve_time_s=0.0)


def _print(args, summary: dict, paths: dict, table_text: str | None) -> None:
    from ..infra.report import emit_json, files_lines

    if args.json == "-":
        emit_json(summary, "-")
    if args.quiet or args.json == "-":
        return
    print(summary_text(summary))
    if table_text:
        print("\nside by side on the same reference and plant (end-effector error over "
              "[0, T]):")
        print(table_text)
    print("\n".join([""] + files_lines(paths)))


def summary_text(s: dict) -> str:
    """A few lines: status, end-effector errors, solve-time statistics, constraint margins."""
    e, st = s["ee_error_m"], s["solve_time_ms"]
    reason = f" ({s['status_reason']})" if s.get("status_reason") else ""
    lines = [f"status: {s['status']}{reason}  (reference: {s['reference']})",
             f"end-effector error over the reference: max {e['max'] * 1e3:.3f} mm, rms "
             f"{e['rms'] * 1e3:.3f} mm, at its end {e['final'] * 1e3:.3f} mm"]
    h = s.get("ee_error_hold_m")
    if h:
        lines.append(f"holding the final point: max {h['max'] * 1e3:.3f} mm, final "
                     f"{h['final'] * 1e3:.3f} mm")
    lines.append(f"controller step: mean {st['mean']:.3f} ms, p99 {st['p99']:.3f} ms, max "
                 f"{st['max']:.3f} ms, {st['deadline_misses']} deadline misses in "
                 f"{st['control_steps']} steps, {st['iterations_per_step']} iteration(s) "
                 f"each, {st['failed_steps']} failed")
    for k, m in s.get("constraints", {}).items():
        lines.append(f"{k}: smallest margin {m['min_margin']:.4g} "
                     f"({'VIOLATED' if m['violated'] else 'kept'})")
    return "\n".join(lines)
