"""``qm-pin urdf``: write the URDF generated from a parameter set."""

from __future__ import annotations

import argparse

from ..checks import output_file
from ..params import TABLE_II, Params
from ..urdf import default_urdf_path, write_urdf


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("urdf", help="generate the URDF from a parameter set (Table II by default)")
    p.add_argument("--params", metavar="TOML", help="parameter file (default: Table II)")
    p.add_argument("--out", default=str(default_urdf_path()),
                   help="output file (default: %(default)s)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    output_file("--out", args.out)
    from ..atomic import OutputSet

    params = Params.from_toml(args.params) if args.params else TABLE_II
    with OutputSet(files=(args.out,)):  # committed as the run's output
        path = write_urdf(args.out, params)
    print(f"wrote {path}")
    return 0
