"""``qm-pin validate``: the hand-derived model against Pinocchio, and the paper's errata."""

from __future__ import annotations

import argparse

from ..infra.checks import arg_int, output_file
from ..infra.errors import QmPinError
from ..model.params import TABLE_II, Params
from . import options as O


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="cross-validate the paper's model against Pinocchio")
    p.add_argument("--samples", type=arg_int(), default=1000, help="random states")
    O.add(p, "--seed", default=0, detail="of the random states")
    O.add(p, "--json", default_text="none")
    O.add(p, "--quiet", detail="the exit status says pass (0) or fail (1)")
    O.add(p, "--params", default_text="Table II")
    O.add(p, "--engine", choices=("pinocchio", "pinocchio-casadi", "mujoco"),
          default="pinocchio",
          detail="the reference the paper's model is checked against (pinocchio-casadi builds "
                 "its generator on first use; mujoco needs pip install 'qm-pin[mujoco]' and "
                 "is checked against both others)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..validation.hand_model import MAX_SAMPLES, MAX_SEED

    if not 1 <= args.samples <= MAX_SAMPLES:
        raise QmPinError(f"--samples must be >= 1 and <= {MAX_SAMPLES}, got {args.samples}")
    if not 0 <= args.seed <= MAX_SEED:
        raise QmPinError(f"--seed must be >= 0 and <= {MAX_SEED}, got {args.seed}")
    if args.json and args.json != "-":
        output_file("--json", args.json)
    if getattr(args, "engine", "pinocchio") == "pinocchio-casadi":
        from ..validation.pincasadi_engine import format_report, run as validate
    elif getattr(args, "engine", "pinocchio") == "mujoco":
        from ..validation.mujoco_engine import format_report, require_mujoco, run as validate

        require_mujoco()
    else:
        from ..validation.hand_model import format_report, run as validate

    params = Params.from_toml(args.params) if args.params else TABLE_II
    from ..infra.report import emit_json, files_lines

    report = validate(args.samples, args.seed, params)
    written = None
    if args.json and args.json != "-":
        from ..infra.atomic import OutputSet

        with OutputSet(files=(args.json,)):  # committed as the run's output
            written = emit_json(report, args.json)
    elif args.json:
        emit_json(report, "-")
    if not args.quiet and args.json != "-":
        print(format_report(report))
        if written is not None:
            print("\n".join([""] + files_lines({"json": written})))
    return 0 if report["passed"] else 1
