"""The options that more than one ``qm-pin`` command takes: one home for each one's meaning.

An option name means one thing in every command.  :data:`OPTIONS` holds each shared option
once: its spelling, its meaning (the first words of its ``--help``), its type and arity.  A
command adds it with :func:`add`, giving its own default (shown in ``--help``), a clause of
detail that says how the meaning applies there, and, for an option with a vocabulary of
choices, the words it accepts (each word means one thing too).  An option that one command
alone takes is defined in that command's module.  ``tests/test_cli_options.py`` reads every
command's parser and fails if one name has two meanings, or if a name that two commands use
is not defined here.

:data:`RENAMED`: spellings that changed so that no name means two things, kept for one
release as deprecated aliases (:func:`add_alias`): they still work, print one warning line
on stderr, and are not shown in ``--help``.

:class:`HelpFormatter` ends every option's help with its default, ``(default: ...)``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import Any, Callable

from ..infra.checks import arg_float, arg_int


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions as written; each option's help ends with ``(default: ...)``: the help's
    own words when it states its default, else ``on``/``off`` for a flag, else the value."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "(default" in text or action.default is argparse.SUPPRESS:
            return text
        if not action.option_strings and action.nargs not in ("?", "*"):
            return text  # a required positional argument has no default
        if action.nargs == 0:  # a flag (store_true, --x/--no-x)
            return f"{text} (default: {'on' if action.default else 'off'})"
        return f"{text} (default: %(default)s)"


def help_text(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The help of ``action`` as ``parser``'s ``--help`` prints it (on one line)."""
    formatter = parser._get_formatter()  # argparse's own expansion of %(default)s
    return " ".join(formatter._expand_help(action).split())


class Toggle(argparse.BooleanOptionalAction):
    """``--x`` / ``--no-x``; the help's default is :class:`HelpFormatter`'s (argparse's own
    would print ``(default: True)``)."""

    def __init__(self, option_strings, dest, default=None, help=None, **kwargs):
        super().__init__(option_strings, dest, default=default, help=None, **kwargs)
        self.help = help


@dataclass(frozen=True)
class Option:
    """A shared option: its spellings, meaning, and argparse type, arity and vocabulary."""

    flags: tuple[str, ...]
    meaning: str
    type: Callable[[str], Any] | None = None
    metavar: str | tuple[str, ...] | None = None
    nargs: int | str | None = None
    action: str | type[argparse.Action] | None = None
    #: the vocabulary: every word a command may accept, with its one meaning
    choices: dict[str, str] | None = None

    @property
    def name(self) -> str:
        return self.flags[0]

    @property
    def spellings(self) -> tuple[str, ...]:
        """Every option string on the command line (``--x`` and ``--no-x`` for a toggle)."""
        if self.action is Toggle:
            return self.flags + tuple(f"--no-{f[2:]}" for f in self.flags if f.startswith("--"))
        return self.flags


def _options(*items: Option) -> dict[str, Option]:
    return {o.name: o for o in items}


#: Every option of two or more commands, by its long spelling.
OPTIONS: dict[str, Option] = _options(
    # ---------------------------------------------------------------- inputs
    Option(("--params",), "parameter file of the paper's vehicle (TOML of Table II's names, "
           "docs/conventions.md)", metavar="TOML"),
    Option(("--plant-params",), "parameter file of the simulated plant alone, unknown to the "
           "controller", metavar="TOML"),
    Option(("--problem",), "the optimal control problem (its targets and bounds)",
           choices={"canonical": "the benchmark problem of the README",
                    "demining": "the demining problem (ground, tilt and thrust bounds)"}),
    Option(("--target",), "end-effector target position, m in frame I", type=arg_float(),
           nargs=3, metavar=("X", "Y", "Z")),
    Option(("--seed",), "seed of the random numbers", type=arg_int(), metavar="N"),
    Option(("--engine",), "the implementation that computes the rigid-body dynamics",
           choices={"pinocchio": "Pinocchio's own algorithms (pin.aba, pin.rnea)",
                    "pinocchio-casadi": "Pinocchio's algorithms as CasADi Functions "
                                        "(qm_pin.model.pincasadi)",
                    "mujoco": "MuJoCo on the same URDF",
                    "casadi": "pin.aba's CasADi port, compiled (qm_pin.sim)"}),
    # ---------------------------------------------------------------- the vehicle
    Option(("--vehicle",), "a vehicle of example-robot-data with a known thruster layout",
           choices={"borinot": "Borinot, the hexarotor flying arm "
                               "(qm_pin.model.thrusters.borinot_layout)"}),
    Option(("--urdf",), "URDF of the vehicle (free-flyer root)", metavar="FILE"),
    Option(("--thrusters",), "thruster layout of the --urdf vehicle (see "
           "qm_pin.model.thrusters.layout_from_toml)", metavar="TOML"),
    Option(("--ee",), "end-effector frame of the --urdf vehicle", metavar="FRAME"),
    # ---------------------------------------------------------------- trajectory optimisation
    Option(("--horizon",), "final time T of the optimised trajectory, s", type=arg_float(),
           metavar="S"),
    Option(("--knots",), "steps N of the optimised trajectory", type=arg_int(), metavar="N"),
    Option(("--step",), "the model's integrator from one knot to the next",
           choices={"euler": "semi-implicit Euler (as Crocoddyl's)", "rk4": "RK4"}),
    Option(("--max-iter",), "largest number of solver iterations", type=arg_int(),
           metavar="N"),
    # ---------------------------------------------------------------- closed loop
    Option(("--controller",), "the internal model of the paper's controller",
           choices={"exact": "the model that equals Pinocchio",
                    "paper": "the paper's small-angle laws as printed (corrected)"}),
    Option(("--duration",), "duration of each quintic of the paper's reference, s",
           type=arg_float(), metavar="S"),
    Option(("--t-final",), "simulated time, s", type=arg_float(), metavar="S"),
    Option(("--dt",), "RK4 step of the plant, s", type=arg_float(), metavar="S"),
    Option(("--saturation",), "rotor speeds of the plant clipped to [0, W_max] "
           "(--no-saturation: not clipped)", action=Toggle),
    Option(("--motor-lag",), "time constant of the plant's first-order rotor-speed lag, s "
           "(unknown to the controller)", type=arg_float(), metavar="S"),
    Option(("--payload",), "point mass at the plant's end effector, kg (unknown to the "
           "controller)", type=arg_float(), metavar="KG"),
    Option(("--xy-feedback",), "gains of an outer X/Y position loop around the paper's "
           "controller", type=arg_float(), nargs=2, metavar=("KP", "KD")),
    # ---------------------------------------------------------------- outputs
    Option(("--out",), "where the results are written", metavar="DIR"),
    Option(("--json",), "also write the summary as JSON to FILE; '-' prints it on stdout "
           "instead of the table", metavar="FILE"),
    Option(("--no-html",), "do not write the viewer's HTML page", action="store_true"),
    Option(("--no-progress",), "no progress bar", action="store_true"),
    Option(("--quiet", "-q"), "print nothing but errors", action="store_true"),
)

#: The options that choose a vehicle other than the paper's (:func:`add_vehicle`).
VEHICLE_OPTIONS = ("--vehicle", "--urdf", "--thrusters", "--ee")


def add_vehicle(parser: argparse.ArgumentParser, title: str) -> argparse._ArgumentGroup:
    """The group of :data:`VEHICLE_OPTIONS` (default: the paper's quadrotor)."""
    group = parser.add_argument_group(title)
    for name in VEHICLE_OPTIONS:
        add(group, name, default_text="the paper's")
    return group


def other_vehicle(args: argparse.Namespace) -> bool:
    """True if the command line chose a vehicle other than the paper's."""
    return bool(args.vehicle or args.urdf or args.thrusters or args.ee)


def chosen_vehicle(args: argparse.Namespace):
    """(vehicle, actuation) chosen by --vehicle or --urdf/--thrusters/--ee, else None.

    One-line :class:`~qm_pin.infra.errors.QmPinError` for conflicting options, and the files'
    own errors (a URDF that does not parse, an unknown frame, a malformed thruster file, a
    layout that cannot hover): the vehicle is read, nothing is built (its CasADi functions
    are made when a solver first needs them).
    """
    from ocp.vehicles import from_files, vehicle_named

    from ..infra.errors import QmPinError

    if args.vehicle and (args.urdf or args.thrusters or args.ee):
        raise QmPinError("give either --vehicle or --urdf/--thrusters/--ee, not both")
    if other_vehicle(args) and args.params:
        raise QmPinError("--params sets the paper's vehicle; with --urdf/--vehicle the URDF "
                         "and the thruster layout define the vehicle")
    if args.vehicle:
        return vehicle_named(args.vehicle)
    if other_vehicle(args):
        if not (args.urdf and args.thrusters and args.ee):
            raise QmPinError("another vehicle needs --urdf FILE, --thrusters TOML and --ee FRAME")
        return from_files(args.urdf, args.thrusters, args.ee)
    return None


#: Spellings replaced so that one name means one thing, per command: old -> new.  Each old
#: spelling still works for one release (a deprecated alias, one warning line on stderr).
RENAMED: dict[str, dict[str, str]] = {
    "mpc": {"--horizon": "--prediction-horizon", "--knots": "--prediction-knots",
            "--duration": "--t-final"},
}


def add(parser: argparse.ArgumentParser | argparse._ArgumentGroup, name: str, *,
        default: Any = None, detail: str | None = None, default_text: str | None = None,
        choices: tuple[str, ...] | None = None, metavar: str | None = None) -> argparse.Action:
    """Add the shared option ``name`` to ``parser`` (or an argument group).

    ``detail``: how the meaning applies in this command (after the meaning, ``; detail``).
    ``default_text``: the default in words, when the value alone does not say it (None).
    ``choices``: the words of the option's vocabulary this command accepts (default all).
    ``metavar``: this command's name for the value (``--out FILE`` of ``qm-pin urdf``).
    """
    opt = OPTIONS[name]
    if opt.action == "store_true" and default is None:
        default = False
    kwargs: dict[str, Any] = {"default": default}
    for key in ("action", "type", "nargs"):
        if getattr(opt, key) is not None:
            kwargs[key] = getattr(opt, key)
    if opt.metavar is not None or metavar is not None:
        kwargs["metavar"] = metavar or opt.metavar
    words = ""
    if opt.choices is not None:
        kwargs["choices"] = tuple(opt.choices) if choices is None else tuple(choices)
        unknown = set(kwargs["choices"]) - set(opt.choices)
        if unknown:
            raise ValueError(f"{name}: {sorted(unknown)} are not words of its vocabulary")
        words = " (" + "; ".join(f"{w}: {opt.choices[w]}" for w in kwargs["choices"]) + ")"
    elif choices is not None:
        raise ValueError(f"{name} has no vocabulary of choices")
    kwargs["help"] = (opt.meaning + words + (f"; {detail}" if detail else "")
                      + (f" (default: {default_text})" if default_text is not None else ""))
    action = parser.add_argument(*opt.flags, **kwargs)
    action.option = opt  # the registry entry (read by tests/test_cli_options.py)
    return action


class _Deprecated(argparse._StoreAction):
    """An old spelling: stores as its new one does, after one warning line on stderr."""

    def __init__(self, option_strings, dest, new: str = "", **kwargs):
        super().__init__(option_strings, dest, **kwargs)
        self.new = new

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog}: warning: {option_string} is deprecated and will be removed in "
              f"the next release: use {self.new}", file=sys.stderr)
        super().__call__(parser, namespace, values, option_string)


def add_alias(parser: argparse.ArgumentParser | argparse._ArgumentGroup, command: str,
              old: str, new: argparse.Action) -> argparse.Action:
    """The deprecated spelling ``old`` of ``new`` (an action of ``command``, see RENAMED)."""
    if RENAMED.get(command, {}).get(old) not in new.option_strings:
        raise ValueError(f"{command} {old} -> {new.option_strings}: not in RENAMED")
    action = parser.add_argument(old, action=_Deprecated, new=new.option_strings[0],
                                 dest=new.dest, type=new.type, nargs=new.nargs,
                                 metavar=new.metavar, default=argparse.SUPPRESS,
                                 help=argparse.SUPPRESS)
    action.deprecated_for = new
    return action
