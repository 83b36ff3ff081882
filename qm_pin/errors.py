"""Exceptions that signal a user error (bad input), reported by the CLI in one line."""

from __future__ import annotations


class QmPinError(Exception):
    """Base class of every error that the user can fix (bad file, bad value, bad target).

    The command line prints ``qm-pin: error: <message>`` and exits with status 2; it never
    shows a traceback for these.
    """


class ParameterError(QmPinError, ValueError):
    """A parameter set (or its TOML file) is malformed: the message names the field."""


class ModelError(QmPinError):
    """A URDF or model file cannot be used: the message names the file and the problem."""


class SimulationError(QmPinError):
    """A simulation stopped on a bad state (NaN, singular tilt); results up to then are kept."""


class InfeasibleReferenceError(QmPinError):
    """A reference the controller cannot realise (e.g. eqs. 56-57 undefined where the
    specific force that the thrust must produce vanishes); raised before the run starts."""


class InputError(QmPinError, ValueError):
    """A value given to a command or a public function is out of its allowed range, or two
    options conflict: the message names the field and the allowed range
    (see :mod:`qm_pin.checks`)."""


class InputTypeError(InputError, TypeError):
    """A value given to a public function has the wrong type: the message names the field
    and the type expected."""
