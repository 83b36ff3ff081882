"""``qm-pin validate``: the hand-derived model against Pinocchio, and the paper's errata."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..checks import arg_int, output_file
from ..errors import QmPinError
from ..params import TABLE_II, Params


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="cross-validate the paper's model against Pinocchio")
    p.add_argument("--samples", type=arg_int(), default=1000, help="random states (default 1000)")
    p.add_argument("--seed", type=arg_int(), default=0, help="random seed (default 0)")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    p.add_argument("--params", metavar="TOML", help="parameter file (default: Table II)")
    p.add_argument("--engine", choices=("pinocchio", "pinocchio-casadi"), default="pinocchio",
                   help="reference: the pin bindings (default), or the Pinocchio-CasADi "
                        "Functions of qm_pin.pincasadi (builds its generator on first use)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..validate import MAX_SAMPLES, MAX_SEED

    if not 1 <= args.samples <= MAX_SAMPLES:
        raise QmPinError(f"--samples must be >= 1 and <= {MAX_SAMPLES}, got {args.samples}")
    if not 0 <= args.seed <= MAX_SEED:
        raise QmPinError(f"--seed must be >= 0 and <= {MAX_SEED}, got {args.seed}")
    if args.json:
        output_file("--json", args.json)
    if getattr(args, "engine", "pinocchio") == "pinocchio-casadi":
        from ..pincasadi.validate import format_report, run as validate
    else:
        from ..validate import format_report, run as validate

    params = Params.from_toml(args.params) if args.params else TABLE_II
    report = validate(args.samples, args.seed, params)
    print(format_report(report))
    if args.json:
        try:
            Path(args.json).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        except OSError as exc:
            raise QmPinError(f"cannot write {args.json}: {exc.strerror}") from None
        print(f"wrote {args.json}")
    return 0 if report["passed"] else 1
