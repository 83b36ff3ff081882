"""Rotor actuation (docs/conventions.md, eqs. 48-53 and the mixer eq. 55).

"+" layout: rotor 1 at (+d, 0, 0), 2 at (0, -d, 0), 3 at (-d, 0, 0), 4 at (0, +d, 0) in B,
each pushing ``F_j = b W_j^2`` along +z_B.  Body wrench (in B, about the CoM):

    T   = F1 + F2 + F3 + F4                     (eq. 48)
    Ta1 = d (F4 - F2)                           (eq. 50)
    Ta2 = d (F3 - F1)                           (eq. 51)
    Ta3 = Kd (-W1^2 + W2^2 - W3^2 + W4^2)       (eq. 52)

and the rotors' gyroscopic moment ``(-Ir q W, +Ir p W, 0)`` with ``W = W1 - W2 + W3 - W4``
(eqs. 45-46, 53), ``(p, q)`` the body rates.  Works on numpy and CasADi.
"""

from __future__ import annotations

import numpy as np

from . import _math as M
from .params import Params
from .thrusters import ROTOR_POSITIONS_D, YAW_SIGNS

#: Signs of W_j in the gyroscopic speed W (eq. 53): each rotor's spin (+1 counter-clockwise
#: about z_B), the opposite of its drag moment's sign.
GYRO_SIGNS = tuple(-s for s in YAW_SIGNS)

__all__ = ["ROTOR_POSITIONS_D", "YAW_SIGNS", "GYRO_SIGNS", "mixer_matrix",
           "wrench_from_speeds_squared", "gyroscopic_moment", "gyro_speed",
           "generalized_force", "speeds_squared_from_wrench"]


def mixer_matrix(p: Params) -> np.ndarray:
    """G of eq. (55), corrected: [T, Ta1, Ta2, Ta3] = G [W1^2, W2^2, W3^2, W4^2].

    The paper prints rows 2-3 garbled ("0 -d b 0 d b"); from eqs. 48-52 they are
    d b (0, -1, 0, 1) and d b (-1, 0, 1, 0).  Derived from the rotor layout of
    :mod:`qm_pin.model.thrusters` (see :func:`_mixer_rows`; equal to the allocation of
    :func:`qm_pin.model.thrusters.paper_layout`, tests/test_rotor_layout.py).
    """
    return np.array(_mixer_rows(p), dtype=float)


def _mixer_rows(p) -> tuple:
    """Rows of G (eq. 55) from the "+" layout of :mod:`qm_pin.model.thrusters` (rotor j at
    ``d ROTOR_POSITIONS_D[j]``, axis z_B, yaw sign ``YAW_SIGNS[j]``): column j is
    ``b (1, (r_j x z_B)_x, (r_j x z_B)_y)`` and ``YAW_SIGNS[j] Kd``.  Numbers, or CasADi
    symbols for symbolic parameters (the simulator's plant takes its parameters as inputs)."""
    cols = [(p.b, p.b * (p.d * y), -p.b * (p.d * x), yaw * p.Kd)
            for (x, y, _), yaw in zip(ROTOR_POSITIONS_D, YAW_SIGNS, strict=True)]
    return tuple(tuple(c[i] for c in cols) for i in range(4))


def wrench_from_speeds_squared(p: Params, W2) -> tuple:
    """(T, Ta) from squared rotor speeds W_j^2 (rad^2/s^2): eqs. (48)-(52).

    ``p`` may hold CasADi symbols (the simulator's plant takes its parameters as inputs).
    """
    G = _mixer_rows(p)
    rows = [sum(G[i][j] * W2[j] for j in range(4)) for i in range(4)]
    return rows[0], M.concat(rows[1], rows[2], rows[3])


def gyroscopic_moment(p: Params, w_B, W) -> object:
    """Rotor gyroscopic moment in B, N m: (-Ir q W, Ir p W, 0), eqs. (45)-(46)."""
    return M.concat(-p.Ir * w_B[1] * W, p.Ir * w_B[0] * W, 0.0 * W)


def gyro_speed(W) -> object:
    """W = W1 - W2 + W3 - W4 (eq. 53), rad/s."""
    return sum(s * W[j] for j, s in enumerate(GYRO_SIGNS))


def generalized_force(p: Params, w_B, W, tau_joint) -> object:
    """Generalised force (8) on (q, v) of the rotor speeds W (rad/s) and joint torques.

    ``[0, 0, T, Ta + gyro, tau1, tau2]`` in Pinocchio's free-flyer convention.
    """
    W2 = [W[j] * W[j] for j in range(4)]
    T, Ta = wrench_from_speeds_squared(p, W2)
    n_B = Ta + gyroscopic_moment(p, w_B, gyro_speed(W))
    return M.concat(0.0 * T, 0.0 * T, T, n_B, tau_joint[0], tau_joint[1])


def speeds_squared_from_wrench(p: Params, T: float, Ta) -> np.ndarray:
    """Eq. (55): W_j^2 = G^-1 [T, Ta1, Ta2, Ta3] (numeric; may be negative if infeasible)."""
    return np.linalg.solve(mixer_matrix(p), np.array([T, Ta[0], Ta[1], Ta[2]], dtype=float))
