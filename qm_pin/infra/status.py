"""The status of a closed-loop run, from its physics: ``ok``, ``saturated``, ``diverged``,
``did not track`` (docs/reliability.md, "Run status").

One home for the words and their thresholds, used by ``qm-pin simulate`` and
:func:`qm_pin.sim.simulate` (and so ``optimize --track``) and by ``qm-pin mpc``
(:mod:`ocp.mpc`).  A run whose status is not ``ok`` completed and wrote its results
(under the ``*.partial.*`` names, never over an earlier good result), and the command exits
with :attr:`qm_pin.infra.errors.RunFailed.exit_status` (3).  In the order checked:

* ``diverged``: the loop stopped on a bad state (non-finite or blown-up state, tilt past
  the eq. 59 singularity; for the MPC also an end effector more than 1 m from its
  reference): the run did not reach its end.
* ``saturated``: the rotors were at a limit (a demanded W^2 < 0 clipped to 0, or with
  saturation W_cmd > W_max) for at least :data:`SATURATED_FRACTION` of the simulated time:
  the controller's commands were not what the vehicle flew for most of the run.
* ``did not track``: the largest position error (body X, Y, Z or the end effector) exceeds
  :data:`POSITION_ERROR_MAX`, or the largest angle error (psi, th1, th2) exceeds
  :data:`ANGLE_ERROR_MAX`, over the time the errors are measured (``t >= settle``).

The thresholds are far from what a run that tracks reaches (the paper's scenario: 1.3e-4 m
and 1.5e-4 rad; at rest start 2.4e-3 m; the MPC's end effector a few mm) and flag runs that
lost the reference: half the paper's 1 m motion, or 29 degrees.  The studies
(:mod:`qm_pin.sim.batch`) keep their own, stricter word: ``saturated`` there means any time
at a limit.
"""

from __future__ import annotations

import math

OK, SATURATED, DIVERGED, DID_NOT_TRACK = "ok", "saturated", "diverged", "did not track"
STATUSES = (OK, SATURATED, DIVERGED, DID_NOT_TRACK)

#: ``saturated`` from this fraction of the simulated time at a rotor limit.
SATURATED_FRACTION = 0.5
#: ``did not track`` above this position error (m) ...
POSITION_ERROR_MAX = 0.5
#: ... or this angle error (rad).
ANGLE_ERROR_MAX = 0.5


def run_status(diverged: str | None, saturated_s: float, sim_time_s: float,
               position_error_m: float | None = None,
               angle_error_rad: float | None = None) -> tuple[str, str]:
    """(status, reason) of a run; reason ``""`` for ``ok``.

    ``diverged``: why the loop stopped early, or None; ``saturated_s`` of ``sim_time_s``
    at a rotor limit; the largest position and angle errors (None: not measured, e.g. a run
    shorter than the settling time).  A NaN error counts as not tracked.
    """
    if diverged:
        return DIVERGED, diverged
    if sim_time_s > 0 and saturated_s >= SATURATED_FRACTION * sim_time_s:
        return SATURATED, (f"rotors at a speed limit for {saturated_s:.4g} s of "
                           f"{sim_time_s:.4g} s (the threshold: "
                           f"{SATURATED_FRACTION:.0%} of the run)")
    if position_error_m is not None and not position_error_m <= POSITION_ERROR_MAX:
        return DID_NOT_TRACK, (f"position error {position_error_m:.4g} m, above "
                               f"{POSITION_ERROR_MAX:g} m")
    if angle_error_rad is not None and not angle_error_rad <= ANGLE_ERROR_MAX:
        return DID_NOT_TRACK, (f"angle error {angle_error_rad:.4g} rad, above "
                               f"{ANGLE_ERROR_MAX:g} rad")
    return OK, ""


def failure_text(status: str, reason: str) -> str:
    """``"<status>: <reason>"`` (what ``summary.partial.json`` holds under "failure")."""
    return f"{status}: {reason}" if reason else status


def hover_speed(params, payload: float = 0.0) -> float:
    """Rotor speed (rad/s) at which four rotors carry the vehicle and ``payload`` (kg):
    W = sqrt((M + payload) g / (4 b)), from T = sum_j b W_j^2 (eqs. 48-49) = (M + payload) g."""
    return math.sqrt((params.total_mass + payload) * params.g / (4.0 * params.b))


def check_can_hover(params, payload: float, what: str = "the plant") -> None:
    """Refuse, before a run with saturation, a vehicle whose W_max cannot carry it."""
    from .errors import InputError

    need = hover_speed(params, payload)
    if not params.W_max > need:
        load = f" with the {payload:g} kg payload" if payload else ""
        raise InputError(f"with saturation {what} cannot hover{load}: W_max = "
                         f"{params.W_max:g} rad/s, and hovering needs more than "
                         f"{need:.4g} rad/s (sqrt((M + payload) g / (4 b))); give W_max > "
                         f"{need:.4g} rad/s or drop --saturation")
