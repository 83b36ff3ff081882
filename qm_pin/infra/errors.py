"""Exceptions that signal a user error (bad input) or a run that failed its purpose,
reported by the CLI in one line.

Exit statuses of ``qm-pin`` (docs/reliability.md): 0 done,
1 an internal error or a failed check (``validate``), 2 bad input or a request that cannot be
met (:class:`QmPinError`), 3 a run that completed and wrote its results but failed its
purpose (:class:`RunFailed`: a simulation or MPC episode that diverged, saturated or did not
track), 130 / 143 stopped by SIGINT / SIGTERM before writing anything.
"""

from __future__ import annotations


class QmPinError(Exception):
    """Base class of every error that the user can fix (bad file, bad value, bad target).

    The command line prints ``qm-pin: error: <message>`` and exits with status
    ``exit_status`` (2); it never shows a traceback for these.
    """

    exit_status = 2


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
    (see :mod:`qm_pin.infra.checks`)."""


class InputTypeError(InputError, TypeError):
    """A value given to a public function has the wrong type: the message names the field
    and the type expected."""


class RunFailed(QmPinError):
    """A run completed and its results were written, but it failed its purpose (its status
    is not ``ok``: diverged, saturated, did not track; :mod:`qm_pin.infra.status`).  Exit status
    3."""

    exit_status = 3
