"""``qm-pin urdf``: the URDF generated from a parameter set, on stdout or into ``--out FILE``.

Never over the committed ``urdf/qm_pin.urdf`` unless asked: ``qm-pin urdf --out
urdf/qm_pin.urdf`` regenerates it.
"""

from __future__ import annotations

import argparse
import sys

from ..infra.checks import output_file
from ..model.params import TABLE_II, Params
from ..model.urdf import generate_urdf, write_urdf
from . import options as O


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("urdf", help="generate the URDF from a parameter set (Table II by default)",
                       description=__doc__)
    O.add(p, "--params", default_text="Table II")
    O.add(p, "--out", metavar="FILE", detail="a file", default_text="stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.out is not None:
        output_file("--out", args.out)
    params = Params.from_toml(args.params) if args.params else TABLE_II
    if args.out is None:
        sys.stdout.write(generate_urdf(params))
        return 0
    from ..infra.atomic import OutputSet

    with OutputSet(files=(args.out,)):  # committed as the run's output
        path = write_urdf(args.out, params)
    print(f"wrote {path}")
    return 0
