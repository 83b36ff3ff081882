"""``qm-pin simulate``: the paper's controller on the Pinocchio plant (Fig. 7).

Writes results.npz, summary.json, fig7.png/.svg and results.html (viewer) to ``--out``, as
one set (an interrupted run writes nothing there).  A diverging run keeps what it computed
under its own names (results.partial.npz, summary.partial.json with status "failed"),
leaving an earlier good result in place, reports ``status: diverged: ...`` and exits 2.
"""

from __future__ import annotations

import argparse
import json
import sys

from ..errors import SimulationError
from ..params import TABLE_II, Params


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="closed-loop simulation of the paper's controller",
                       description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="paper", choices=["paper"])
    p.add_argument("--controller", default="exact", choices=["paper", "exact"],
                   help="controller's internal model (default: %(default)s)")
    p.add_argument("--out", default="sim_out", help="output folder (default: %(default)s)")
    p.add_argument("--duration", type=float, default=5.0, help="quintic duration, s")
    p.add_argument("--t-start", type=float, default=0.0, help="quintic start time, s")
    p.add_argument("--t-final", type=float, default=7.0, help="simulated time, s")
    p.add_argument("--dt", type=float, default=1e-3, help="RK4 step, s (default 1e-3)")
    p.add_argument("--control-every", type=int, default=1,
                   help="plant steps per controller sample (default 1)")
    p.add_argument("--integrator", default="rk4", choices=["rk4", "adaptive"])
    p.add_argument("--engine", default="casadi", choices=["casadi", "pinocchio"],
                   help="compiled CasADi closed loop or plain Python loop on pin.aba")
    p.add_argument("--start", default="reference", choices=["reference", "rest"],
                   help="initial state: on the reference at t=0, or at rest")
    p.add_argument("--xy-feedback", type=float, nargs=2, metavar=("KP", "KD"),
                   help="outer X/Y position loop gains (the paper: open loop)")
    p.add_argument("--saturation", action="store_true", help="limit rotor speeds to W_max")
    p.add_argument("--motor-lag", type=float, help="first-order rotor lag time constant, s")
    p.add_argument("--payload", type=float, default=0.0,
                   help="end-effector payload unknown to the controller, kg (Pinocchio engine)")
    p.add_argument("--params", metavar="TOML", help="parameter file (default: Table II)")
    p.add_argument("--rate-jump-window", type=float, default=None, metavar="S",
                   help="duration of the pulse that realises each jump of the attitude-rate "
                        "reference (default: qm_pin.sim.reference.RATE_JUMP_WINDOW)")
    p.add_argument("--no-rate-jumps", action="store_true",
                   help="drop the attitude-rate jumps (the attitude then lags the reference)")
    p.add_argument("--no-html", action="store_true", help="do not write the viewer HTML")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..sim import SimConfig, save_results, simulate

    params = Params.from_toml(args.params) if args.params else TABLE_II
    engine = "pinocchio" if (args.payload or args.integrator == "adaptive") else args.engine
    cfg = SimConfig(scenario=args.scenario, controller=args.controller,
                    duration=args.duration, t_start=args.t_start, t_final=args.t_final,
                    dt=args.dt, control_every=args.control_every, integrator=args.integrator,
                    engine=engine, start=args.start,
                    xy_feedback=tuple(args.xy_feedback) if args.xy_feedback else None,
                    saturation=args.saturation, motor_lag=args.motor_lag,
                    payload=args.payload, rate_jumps=not args.no_rate_jumps,
                    params=params,
                    **({"rate_jump_window": args.rate_jump_window}
                       if args.rate_jump_window is not None else {}))
    try:
        result = simulate(cfg, progress=not args.no_progress)
    except KeyboardInterrupt:  # end the progress line: the CLI's message gets its own line
        if not args.no_progress:
            print(file=sys.stderr)
        raise
    paths = save_results(result, args.out, html=not args.no_html)
    s = result.summary
    print(json.dumps({k: s[k] for k in ("status", "tracking", "sim_time_s", "wall_time_s",
                                        "max_rotor_speed", "saturated_time_s")}, indent=1))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    if s["status"] != "ok":
        raise SimulationError(f"simulation {s['status']} (results up to then saved in "
                              f"{paths['results']})")
    return 0
