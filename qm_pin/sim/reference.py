"""Desired attitude phi_d, theta_d from the nonholonomic constraints (eqs. 56-57), exactly.

The rotors push along z_B only, so the specific force the quadrotor needs,

    u_I = a_I - F_mq_I / m + g e_z                         (eqs. 42-44, F_mq divided by m)

(a_I the desired acceleration of the body CoM in I, F_mq_I the arm's force on the
quadrotor, m the quadrotor's mass), must lie along R_IB e_z.  With psi given this fixes

    sin(phi)   = (u_x sin(psi) - u_y cos(psi)) / |u|           (eq. 56)
    tan(theta) = (u_x cos(psi) + u_y sin(psi)) / u_z           (eq. 57).

F_mq depends on the attitude and its first two derivatives (through the body rates and
accelerations that move the arm), so the constraint is a differential one.  It is solved
by fixed-point iteration on the reference: iteration 0 evaluates F_mq with phi = theta = 0,
iteration k with phi_d, theta_d of iteration k-1 and their exact time derivatives.

Time derivatives are exact: every quantity is a CasADi expression of the *jets* of the six
quintic channels (their derivatives of order 0..5) and ``d/dt`` is the directional
derivative along the jet shift (d/dt c^(k) = c^(k+1), c^(6) = 0 for a quintic).  No
finite differences.  Model: ``exact`` (the body-rate Newton-Euler model that equals
Pinocchio) or ``paper`` (the paper's small-angle wrench, Euler rates taken as body rates).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from .. import _math as M
from .. import newton_euler as NE
from ..kinematics import R_IB_from_euler, euler_rate_jacobian, euler_rate_jacobian_dot
from ..params import Params
from .trajectory import CHANNELS, MAX_ORDER, Reference

#: Layout of a reference sample: 8 coordinates x [value, 1st, 2nd derivative], then F_mq/m.
COORDS = ("x", "y", "z", "phi", "theta", "psi", "th1", "th2")
N_REF = 3 * len(COORDS) + 3
#: Default fixed-point iterations of the attitude constraint (see module docstring).
ITERATIONS = 2


def ref_index(coord: str, order: int = 0) -> int:
    """Index of ``d^order coord / dt^order`` in a reference sample."""
    return 3 * COORDS.index(coord) + order


def attitude_from_constraints(a_I, F_over_m_I, psi, g: float):
    """(phi, theta) from eqs. (56)-(57), force divided by the quadrotor mass (rad).

    Works on numpy numbers and CasADi symbols.
    """
    ux = a_I[0] - F_over_m_I[0]
    uy = a_I[1] - F_over_m_I[1]
    uz = a_I[2] + g - F_over_m_I[2]
    norm = M.sqrt(ux * ux + uy * uy + uz * uz)
    phi = asin((ux * M.sin(psi) - uy * M.cos(psi)) / norm)
    theta = atan2(ux * M.cos(psi) + uy * M.sin(psi), uz)
    return phi, theta


def asin(x):
    return ca.asin(x) if M.is_symbolic(x) else np.arcsin(x)


def atan2(y, x):
    return ca.atan2(y, x) if M.is_symbolic(y, x) else np.arctan2(y, x)


class _Jet:
    """Symbols of the channel jets and the exact time derivative D along them."""

    def __init__(self) -> None:
        n = len(CHANNELS) * (MAX_ORDER + 1)
        self.sym = ca.SX.sym("jet", n)
        self._shift = ca.vertcat(*[
            self.sym[j * (MAX_ORDER + 1) + k + 1] if k < MAX_ORDER else 0.0
            for j in range(len(CHANNELS)) for k in range(MAX_ORDER + 1)])

    def c(self, channel: str, order: int = 0) -> ca.SX:
        return self.sym[CHANNELS.index(channel) * (MAX_ORDER + 1) + order]

    def D(self, expr: ca.SX) -> ca.SX:
        """Total time derivative of ``expr`` (a function of the jets)."""
        return ca.jtimes(expr, self.sym, self._shift)


def _interaction_force_over_m(p: Params, model: str, jet: _Jet, eta, eta_d, eta_dd):
    """F_mq_I / m along the reference for attitude (eta, eta_d, eta_dd) (3 expressions)."""
    a_I = ca.vertcat(*[jet.c(c, 2) for c in ("x", "y", "z")])
    th = [jet.c("th1"), jet.c("th2")]
    dth = [jet.c("th1", 1), jet.c("th2", 1)]
    ddth = [jet.c("th1", 2), jet.c("th2", 2)]
    R_IB = R_IB_from_euler(eta[0], eta[1], eta[2])
    if model == "paper":
        x = ca.vertcat(0, 0, 0, eta, th[0], th[1])
        xd = ca.vertcat(0, 0, 0, eta_d, dth[0], dth[1])
        xdd = ca.vertcat(a_I, eta_dd, ddth[0], ddth[1])
        return NE.interaction_wrench_paper(p, x, xd, xdd)[:3] / p.m
    J = euler_rate_jacobian(eta[0], eta[1])
    w_B = ca.mtimes(J, eta_d)
    dw_B = ca.mtimes(J, eta_dd) + ca.mtimes(euler_rate_jacobian_dot(eta[0], eta[1], eta_d[0],
                                                                     eta_d[1]), eta_d)
    a_B = ca.mtimes(R_IB.T, a_I)
    _, F_mq_B, _ = NE.arm_rnea(p, R_IB, w_B, a_B, dw_B, th, dth, ddth)
    return ca.mtimes(R_IB, F_mq_B) / p.m


def _cse3(phi: ca.SX, theta: ca.SX, F: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Common-subexpression elimination of one iterate (keeps the next D cheap)."""
    out = ca.cse(ca.vertcat(phi, theta, F))
    return out[0], out[1], out[2:5]


@lru_cache(maxsize=8)
def reference_function(p: Params, model: str = "exact",
                       iterations: int = ITERATIONS) -> ca.Function:
    """CasADi Function ``jet (36) -> sample (27)`` (layout :data:`COORDS`, then F_mq_I/m)."""
    if model not in ("exact", "paper"):
        raise ValueError(f"unknown controller model '{model}' (choose 'exact' or 'paper')")
    jet = _Jet()
    a_I = ca.vertcat(*[jet.c(c, 2) for c in ("x", "y", "z")])
    psi = jet.c("psi")
    zero = ca.SX(0.0)
    phi, theta = zero, zero
    F = ca.SX.zeros(3)
    for _ in range(iterations + 1):
        eta = ca.vertcat(phi, theta, psi)
        eta_d = jet.D(eta)
        eta_dd = jet.D(eta_d)
        F = _interaction_force_over_m(p, model, jet, eta, eta_d, eta_dd)
        phi, theta = attitude_from_constraints(a_I, F, psi, p.g)
        phi, theta, F = _cse3(phi, theta, F)
    rows = []
    for coord in COORDS:
        if coord == "phi":
            base = phi
        elif coord == "theta":
            base = theta
        else:
            base = jet.c(coord)
        d1 = jet.D(base)
        rows += [base, d1, jet.D(d1)]
    out = ca.cse(ca.vertcat(*rows, F))
    return ca.Function(f"reference_{model}", [jet.sym], [out], ["jet"], ["sample"])


def sample_reference(p: Params, reference: Reference, t: np.ndarray, model: str = "exact",
                     iterations: int = ITERATIONS) -> np.ndarray:
    """Reference samples at times ``t``: array ``(len(t), N_REF)`` (SI units, rad)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    jets = reference.jets(t).reshape(t.size, -1).T
    f = reference_function(p, model, iterations)
    return np.asarray(f.map(t.size)(jets)).T
