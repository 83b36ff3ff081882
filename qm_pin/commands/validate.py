"""``qm-pin validate``: the hand-derived model against Pinocchio, and the paper's errata."""

from __future__ import annotations

import argparse
from ..atomic import save_json
from ..errors import QmPinError
from ..params import TABLE_II, Params


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="cross-validate the paper's model against Pinocchio")
    p.add_argument("--samples", type=int, default=1000, help="random states (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    p.add_argument("--params", metavar="TOML", help="parameter file (default: Table II)")
    p.add_argument("--engine", choices=("pinocchio", "pinocchio-casadi"), default="pinocchio",
                   help="reference: the pin bindings (default), or the Pinocchio-CasADi "
                        "Functions of qm_pin.pincasadi (builds its generator on first use)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.samples < 1:
        raise QmPinError(f"--samples must be >= 1, got {args.samples}")
    if getattr(args, "engine", "pinocchio") == "pinocchio-casadi":
        from ..pincasadi.validate import format_report, run as validate
    else:
        from ..validate import format_report, run as validate

    params = Params.from_toml(args.params) if args.params else TABLE_II
    report = validate(args.samples, args.seed, params)
    print(format_report(report))
    if args.json:
        save_json(args.json, report)
        print(f"wrote {args.json}")
    return 0 if report["passed"] else 1
