"""``qm-pin study KIND``: many simulations or optimisations on Dask (qm_pin.studies).

Kinds: robustness (the paper scenario under sampled plant uncertainty), reach-map (grid of
end-effector targets solved with qm-pin optimize's problem), gains (Table III gains).
Factors: --vary NAME=KIND(args), KIND one of normal(MEAN,STD), uniform(LO,HI), fixed(V),
grid(LO,HI,N), values(a,b,...); robustness factors m Ix Iy Iz I_body L0 L1 L2 m0 m1 m2 b Kd Ir are
relative errors (0.05 = +5 %) of the nominal model (--params, Table II by default), payload
in kg, motor_lag in s (all of the plant only: the controller keeps the nominal model),
initial-state errors x0_position (m, frame I), x0_velocity (m/s, frame I), x0_attitude (rad,
rotation vector in B), x0_arm (rad), each component drawn in turn; gains CHANNEL.Kp|Kd|Ki;
reach-map x y z in m.  Without factors, the defaults of qm_pin.studies.default_factors.
Writes OUT/rows/chunk-*.parquet (one row per run), OUT/study.json and the figures.
"""

from __future__ import annotations

import argparse

from ..infra.checks import arg_int
from ..infra.errors import QmPinError
from . import options as O


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="robustness / reach-map / gains studies on Dask",
                       description=__doc__)
    p.add_argument("kind", choices=("robustness", "reach-map", "gains"))
    p.add_argument("--file", metavar="TOML", help="study file (kind, runs, seed, [scenario], "
                   "[factors]); command-line options override it (default: none)")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=KIND(ARGS)",
                   help="a varied factor (repeatable), e.g. m=normal(0,0.05) (default: the "
                        "file's, else qm_pin.studies.default_factors)")
    p.add_argument("--runs", type=arg_int(1), help="samples (per grid point) (default: the "
                   "file's, else 100 for robustness, 1 otherwise)")
    O.add(p, "--seed", detail="of the sampled factors", default_text="the file's, else 0")
    O.add(p, "--out", detail="a folder", default_text="study_out/KIND")
    p.add_argument("--resume", action="store_true", help="complete the study in --out")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="existing Dask scheduler, tcp://HOST:PORT (default: "
                        "$DASK_SCHEDULER_ADDRESS, else an embedded cluster on 127.0.0.1)")
    p.add_argument("--workers", type=arg_int(1), help="embedded cluster: worker processes "
                   "(default: one per core)")
    p.add_argument("--chunk", type=arg_int(1), help="rows per task (default: sized from the "
                   "measured row cost to ~10 s per task)")
    O.add(p, "--no-progress")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    O.add(p, "--params", detail="the nominal model of every run: the controller's, and the "
          "plant's before the sampled relative errors", default_text="the file's, else Table II")
    sim = p.add_argument_group("scenario of robustness and gains (SimConfig; default: the "
                               "file's [scenario], else SimConfig's)")
    file_or = "the file's, else qm-pin simulate's"
    O.add(sim, "--controller", default_text=file_or)
    O.add(sim, "--t-final", default_text=file_or)
    O.add(sim, "--duration", default_text=file_or)
    O.add(sim, "--dt", default_text=file_or)
    O.add(sim, "--saturation", default_text=file_or)
    O.add(sim, "--motor-lag", detail="of every run", default_text="the file's, else no lag")
    O.add(sim, "--payload", detail="of every run", default_text=file_or)
    reach = p.add_argument_group("scenario of reach-map (qm-pin optimize's problem; default: "
                                 "the file's [scenario], else qm-pin optimize's)")
    file_or = "the file's, else qm-pin optimize's"
    O.add(reach, "--problem", default_text=file_or)
    O.add(reach, "--knots", default_text=file_or)
    O.add(reach, "--horizon", default_text=file_or)
    O.add(reach, "--max-iter", default_text=file_or)
    p.set_defaults(func=run)


_SIM = ("controller", "t_final", "duration", "dt", "saturation", "motor_lag", "payload")
_REACH = ("problem", "knots", "horizon", "max_iter")


def definition(args: argparse.Namespace):
    """The StudyDefinition of the options (file first, then the command line)."""
    from ..studies import StudyDefinition, default_factors, load_study_file, parse_factor

    base = load_study_file(args.file) if args.file else {}
    if base.get("kind", args.kind) != args.kind:
        raise QmPinError(f"{args.file} defines a {base['kind']} study, not {args.kind}")
    scenario = dict(base.get("scenario", {}))
    own, other = (_REACH, _SIM) if args.kind == "reach-map" else (_SIM, _REACH)
    for name in other:
        if getattr(args, name) is not None:
            raise QmPinError(f"--{name.replace('_', '-')} does not apply to a {args.kind} study")
    scenario.update({n: getattr(args, n) for n in own if getattr(args, n) is not None})
    if args.params:  # the values themselves: they are part of the study's id
        from ..model.params import Params

        scenario["params"] = Params.from_toml(args.params).as_dict()
    factors = {f.name: f for f in base.get("factors", ())}
    factors.update({f.name: f for f in map(parse_factor, args.vary)})
    if not factors:
        factors = {f.name: f for f in default_factors(args.kind, scenario)}
    runs = args.runs if args.runs is not None else base.get(
        "runs", 100 if args.kind == "robustness" else 1)
    seed = args.seed if args.seed is not None else base.get("seed", 0)
    return StudyDefinition(args.kind, tuple(factors.values()), runs=runs, seed=seed,
                           scenario=scenario)


def run(args: argparse.Namespace) -> int:
    import json

    from ..studies import load_results, run_study

    defn = definition(args)
    out = args.out or f"study_out/{args.kind}"
    res = run_study(defn, out, scheduler=args.scheduler, workers=args.workers,
                    chunk=args.chunk, resume=args.resume, progress=not args.no_progress,
                    figures=not args.no_figures)
    meta = json.loads((res.out_dir / "study.json").read_text(encoding="utf-8"))
    df = load_results(out)
    print(f"study {defn.study_id} ({defn.kind}): {len(df)} of {defn.n_rows} rows, "
          f"{res.computed} computed now in {res.wall_time_s:.1f} s")
    print(json.dumps(meta.get("totals", {}), indent=1))
    print(f"wrote {res.out_dir}/rows/*.parquet, {res.out_dir}/study.json"
          + "".join(f", {res.out_dir}/{f}" for f in meta.get("figures", [])))
    return 0
