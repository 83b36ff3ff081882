"""``qm-pin simulate``: the paper's controller on the Pinocchio plant (Fig. 7).

Writes results.npz, summary.json, fig7.png/.svg and results.html (viewer) to ``--out``, as
one set with the ``--json`` file (an interrupted run writes nothing).  A run that diverged,
saturated or did not track (docs/reliability.md, "Run status") keeps what it computed under
its own names (results.partial.npz, summary.partial.json with status "failed"), leaving an
earlier good result in place, reports its status and exits 3.
"""

from __future__ import annotations

import argparse
import sys

from ..infra.checks import arg_float, arg_int, as_option, output_dir, output_file
from ..infra.errors import InputError, RunFailed
from ..model.params import TABLE_II, Params
from . import options as O


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="closed-loop simulation of the paper's controller",
                       description=__doc__)
    p.add_argument("--scenario", default="paper", choices=["paper"],
                   help="the reference scenario: the paper's quintics")
    O.add(p, "--controller", default="exact")
    O.add(p, "--out", default="sim_out", detail="a folder")
    O.add(p, "--duration", default=5.0)
    p.add_argument("--t-start", type=arg_float(), default=0.0, help="quintic start time, s")
    O.add(p, "--t-final", default=7.0)
    O.add(p, "--dt", default=1e-3)
    p.add_argument("--control-every", type=arg_int(), default=1,
                   help="plant steps per controller sample")
    p.add_argument("--integrator", default="rk4", choices=["rk4", "adaptive"],
                   help="the plant's integrator: fixed-step RK4 or adaptive step doubling")
    O.add(p, "--engine", choices=("casadi", "pinocchio"),
          detail="of the closed loop: compiled, or a plain Python loop on pin.aba",
          default_text="casadi; pinocchio with --integrator adaptive, which only it honours")
    p.add_argument("--start", default="reference", choices=["reference", "rest"],
                   help="initial state: on the reference at t=0, or at rest")
    O.add(p, "--xy-feedback", default_text="none, open loop as in the paper")
    O.add(p, "--saturation", default=False)
    O.add(p, "--motor-lag", default_text="no lag")
    O.add(p, "--payload", default=0.0)
    O.add(p, "--params", detail="the controller's model and, without --plant-params, the "
          "plant", default_text="Table II")
    O.add(p, "--plant-params", default_text="the same as --params")
    p.add_argument("--rate-jump-window", type=arg_float(), default=None, metavar="S",
                   help="duration of the pulse that realises each jump of the attitude-rate "
                        "reference (default: qm_pin.sim.reference.RATE_JUMP_WINDOW)")
    p.add_argument("--no-rate-jumps", action="store_true",
                   help="drop the attitude-rate jumps (the attitude then lags the reference)")
    O.add(p, "--no-html")
    O.add(p, "--no-progress")
    O.add(p, "--json", default_text="none")
    O.add(p, "--quiet", detail="no table, no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..infra.atomic import OutputSet
    from ..sim import save_results, simulate
    from ..infra.status import OK, failure_text

    output_dir("--out", args.out)
    if args.json and args.json != "-":
        output_file("--json", args.json)
    params = Params.from_toml(args.params) if args.params else TABLE_II
    engine = args.engine or ("pinocchio" if args.integrator == "adaptive" else "casadi")
    try:
        cfg = _config(args, engine, params)
    except InputError as exc:
        raise as_option(exc) from None
    from ..infra.report import emit_json, simulation_table

    progress = not (args.no_progress or args.quiet or args.json == "-")
    try:
        result = simulate(cfg, progress=progress)
    except KeyboardInterrupt:  # end the progress line: the CLI's message gets its own line
        if progress:
            print(file=sys.stderr)
        raise
    s = result.summary
    json_file = args.json if args.json and args.json != "-" else None
    with OutputSet(args.out, files=(json_file,) if json_file else ()):  # one commit
        paths = save_results(result, args.out, html=not args.no_html)
        if json_file:
            paths = {**paths, "json": emit_json(s, json_file)}
    if args.json == "-":
        emit_json(s, "-")
    if not args.quiet and args.json != "-":
        print(simulation_table(s, paths))
    if s["status"] != OK:
        raise RunFailed(f"simulation {failure_text(s['status'], s['status_reason'])} "
                        f"(results saved in {paths['results']})")
    return 0


def _config(args: argparse.Namespace, engine: str, params: Params):
    from ..sim import SimConfig

    return SimConfig(scenario=args.scenario, controller=args.controller,
                     duration=args.duration, t_start=args.t_start, t_final=args.t_final,
                     dt=args.dt, control_every=args.control_every, integrator=args.integrator,
                     engine=engine, start=args.start,
                     xy_feedback=tuple(args.xy_feedback) if args.xy_feedback else None,
                     saturation=args.saturation, motor_lag=args.motor_lag,
                     payload=args.payload, rate_jumps=not args.no_rate_jumps,
                     params=params,
                     plant_params=Params.from_toml(args.plant_params) if args.plant_params
                     else None,
                     **({"rate_jump_window": args.rate_jump_window}
                        if args.rate_jump_window is not None else {}))
