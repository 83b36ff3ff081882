"""The ``qm-pin`` command line: a thin layer over the Python API.

Each sub-command lives in :mod:`qm_pin.commands` as a module with ``register(subparsers)``
(adds its parser and sets ``func``).  User errors (:class:`qm_pin.errors.QmPinError`) are
printed as one line and give exit status 2; no traceback.  Bad option values and option
conflicts are refused by argparse or :mod:`qm_pin.checks` in one line, also with status 2.
Any other exception is a bug: one line with its type and a request for a bug report, exit
status 1 (``QM_PIN_DEBUG=1`` shows the traceback).  SIGINT and SIGTERM stop a command
cleanly (:mod:`qm_pin.interrupt`): temporary files removed, child processes ended, one line
on stderr, exit status 130 (SIGINT) or 143 (SIGTERM); see ``docs/reliability.md``.
Run as a program (``argv`` None), ``main`` leaves SIGINT and SIGTERM at their default
actions when it returns, so a signal during interpreter exit prints no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from ._version import __version__
from .commands.options import HelpFormatter
from .errors import QmPinError
from .interrupt import exit_status, handling_signals, received


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block), exit status 2, and whose
    ``--help`` shows every option's default (:class:`qm_pin.commands.options.HelpFormatter`)."""

    def __init__(self, *args, formatter_class=HelpFormatter, **kwargs):
        super().__init__(*args, formatter_class=formatter_class, **kwargs)

    def error(self, message: str):  # noqa: D401 - argparse's signature
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


#: Sub-command modules, in the order ``qm-pin --help`` lists them.
COMMANDS = ("urdf", "validate", "simulate", "optimize", "mpc", "view", "study")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``only`` a known command name, just that sub-command is imported
    (the viewer's and the optimiser's imports take seconds; `qm-pin validate` need not pay)."""
    parser = OneLineParser(
        prog="qm-pin",
        description="Quadrotor manipulation system: URDF, Pinocchio cross-validation of the\n"
                    "paper's Newton-Euler model, simulation, optimal trajectories, viewer.")
    parser.add_argument("--version", action="version", version=f"qm-pin {__version__}")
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
    program = argv is None  # run as `qm-pin` / `python -m qm_pin.cli`: exits after this
    argv = sys.argv[1:] if argv is None else list(argv)
    with handling_signals(then_default=program):
        try:
            parser = build_parser(argv[0] if argv else None)
            args = parser.parse_args(argv)
            if not getattr(args, "func", None):
                parser.print_help()
                return 2
            status = int(args.func(args) or 0)
            if received() is not None:  # a library swallowed the interrupt and went on
                return _stopped(None)
            return status
        except KeyboardInterrupt as exc:
            return _stopped(exc)
        except QmPinError as exc:
            if received() is not None:  # a signal turned into an error deep inside
                return _stopped(exc)
            print(f"qm-pin: error: {_one_line(exc)}", file=sys.stderr)
            return 2
        except MemoryError:
            print("qm-pin: error: out of memory (ask for a smaller run)", file=sys.stderr)
            return 1
        except OSError as exc:  # disk full, file vanished, permission changed during the run
            if received() is not None:
                return _stopped(None)
            where = f" ({exc.filename})" if exc.filename else ""
            print(f"qm-pin: error: {exc.strerror or _one_line(exc)}{where}", file=sys.stderr)
            return 1
        except Exception as exc:  # a bug: visible, one line, never exit 2
            if received() is not None:  # e.g. CasADi wrapping the interrupt in its own error
                return _stopped(None)
            if os.environ.get("QM_PIN_DEBUG"):
                raise
            print(f"qm-pin: internal error: {type(exc).__name__}: {_one_line(exc)} -- this is "
                  "a bug in qm-pin: please report it with the command line (QM_PIN_DEBUG=1 "
                  "shows the traceback)", file=sys.stderr)
            return 1


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 500 else text[:497] + "..."


def _stopped(exc: BaseException | None) -> int:
    import signal

    status = exit_status(exc)
    name = signal.Signals(status - 128).name if status > 128 else "signal"
    print(f"qm-pin: interrupted by {name}; no partial output written over earlier results",
          file=sys.stderr)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
