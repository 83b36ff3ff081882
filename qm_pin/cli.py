"""The ``qm-pin`` command line: a thin layer over the Python API.

Each sub-command lives in :mod:`qm_pin.commands` as a module with ``register(subparsers)``
(adds its parser and sets ``func``).  User errors (:class:`qm_pin.infra.errors.QmPinError`) are
printed as one line and give exit status 2; no traceback.  Bad option values and option
conflicts are refused by argparse or :mod:`qm_pin.infra.checks` in one line, also with status 2.
A run that completed but failed its purpose (:class:`qm_pin.infra.errors.RunFailed`: a simulation
that diverged, saturated or did not track) is one line and exit status 3.
Any other exception is a bug: one line with its type and a request for a bug report, exit
status 1 (``QM_PIN_DEBUG=1`` shows the traceback).  SIGINT and SIGTERM stop a command
cleanly (:mod:`qm_pin.infra.interrupt`): temporary files removed, child processes ended, one line
on stderr, exit status 130 (SIGINT) or 143 (SIGTERM): ``interrupted before writing: earlier
results untouched``; a signal that arrives once the outputs are committed lets the run
finish: ``finished: results written``, with the run's own exit status (never both lines);
see ``docs/reliability.md``.
Run as a program (``argv`` None), ``main`` leaves SIGINT and SIGTERM at their default
actions when it returns, so a signal during interpreter exit prints no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from .infra._version import __version__
from .commands.options import HelpFormatter
from .infra.errors import QmPinError
from .infra.interrupt import committed, exit_status, handling_signals, kept, received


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
            if received() is not None:  # a library swallowed the interrupt and went on,
                return _stopped(None, status)  # or it came once the outputs were in place
            return status
        except KeyboardInterrupt as exc:
            return _stopped(exc, 0)
        except QmPinError as exc:
            if received() is not None and not committed():  # a signal turned into an error
                return _stopped(exc)
            print(f"qm-pin: error: {_one_line(exc)}", file=sys.stderr)
            status = getattr(exc, "exit_status", 2)
            return _stopped(None, status) if received() is not None else status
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


def _stopped(exc: BaseException | None, status: int | None = None) -> int:
    """The one line after a signal, and the exit status: the run's own (``status``) when its
    outputs were already committed, else 128 + the signal."""
    import signal

    code = exit_status(exc)
    name = signal.Signals(code - 128).name if code > 128 else "signal"
    done = committed()
    if done:
        print(f"qm-pin: finished: results written in {', '.join(done)} ({name} held until "
              "they were complete)", file=sys.stderr)
        return 0 if status is None else status
    if kept() is not None:
        print(f"qm-pin: interrupted by {name}: {kept()}", file=sys.stderr)
    else:
        print(f"qm-pin: interrupted by {name} before writing: earlier results untouched",
              file=sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
