"""The ``qm-pin`` command line: a thin layer over the Python API.

Each sub-command lives in :mod:`qm_pin.commands` as a module with ``register(subparsers)``
(adds its parser and sets ``func``).  User errors (:class:`qm_pin.errors.QmPinError`) are
printed as one line and give exit status 2; no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import QmPinError

#: Sub-command modules, in the order ``qm-pin --help`` lists them.
COMMANDS = ("urdf", "validate", "simulate", "optimize", "view", "study")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``only`` a known command name, just that sub-command is imported
    (the viewer's and the optimiser's imports take seconds; `qm-pin validate` need not pay)."""
    parser = argparse.ArgumentParser(
        prog="qm-pin",
        description="Quadrotor manipulation system: URDF, Pinocchio cross-validation of the "
                    "paper's Newton-Euler model, simulation, optimal trajectories, viewer.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS if only not in COMMANDS else (only,):
        try:
            module = importlib.import_module(f"qm_pin.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"qm_pin.commands.{name}":
                raise
            continue
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except QmPinError as exc:
        print(f"qm-pin: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qm-pin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
