"""The ``qm-pin`` command line: a thin layer over the Python API.

Each sub-command lives in :mod:`qm_pin.commands` as a module with ``register(subparsers)``
(adds its parser and sets ``func``).  User errors (:class:`qm_pin.errors.QmPinError`) are
printed as one line and give exit status 2; no traceback.  Bad option values and option
conflicts are refused by argparse or :mod:`qm_pin.checks` in one line, also with status 2.
Any other exception is a bug: one line with its type and a request for a bug report, exit
status 1 (``QM_PIN_DEBUG=1`` shows the traceback).  See ``docs/reliability.md``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from .errors import QmPinError


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block), exit status 2."""

    def error(self, message: str):  # noqa: D401 - argparse's signature
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


#: Sub-command modules, in the order ``qm-pin --help`` lists them.
COMMANDS = ("urdf", "validate", "simulate", "optimize", "view")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``only`` a known command name, just that sub-command is imported
    (the viewer's and the optimiser's imports take seconds; `qm-pin validate` need not pay)."""
    parser = OneLineParser(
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
        print(f"qm-pin: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qm-pin: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        print("qm-pin: error: out of memory (ask for a smaller run)", file=sys.stderr)
        return 1
    except OSError as exc:  # disk full, file vanished, permission changed during the run
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"qm-pin: error: {exc.strerror or _one_line(exc)}{where}", file=sys.stderr)
        return 1
    except Exception as exc:  # a bug: visible, one line, never exit 2
        if os.environ.get("QM_PIN_DEBUG"):
            raise
        print(f"qm-pin: internal error: {type(exc).__name__}: {_one_line(exc)} -- this is a "
              "bug in qm-pin: please report it with the command line (QM_PIN_DEBUG=1 shows "
              "the traceback)", file=sys.stderr)
        return 1


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 500 else text[:497] + "..."


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
