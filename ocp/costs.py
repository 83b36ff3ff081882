"""The objective of :mod:`ocp.problem` as weighted least-squares residuals.

``J = sum_k ||r_run(x_k, u_k, dt, P_k)||^2 + ||r_term(x_N, P_N)||^2`` with

    r_run  = [sqrt(w_F dt) (F - F_h), sqrt(w_tau dt) (tau - tau_h), sqrt(w_v dt) v,
              sqrt(w_a dt) a(x, u), r_ee(x, P_k)]
    r_term = [sqrt(w_vN) v, r_ee(x, P_N)]
    r_ee   = [sP (p_ee_I(q) - p*), sR vec(R_I_ee(q) - R*)]

P_k = (p* (3), sP, R* (9, row-major), sR) holds the end-effector target of knot k (zero
weights where there is none).  The same residuals give IPOPT / fatrop their exact objective
and the Gauss-Newton solver its Hessian approximation 2 J_r^T J_r.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from .model import acceleration, hover
from .problem import Problem, Weights

#: A knot's target parameters P_k: p* (3), sP, R* (3 x 3, row-major), sR.
_P_POS, _P_SP, _P_ROT, _P_SR = slice(0, 3), 3, slice(4, 13), 13
NP = _P_SR + 1  #: length of a knot's target parameters P_k


def knot_parameters(pb: Problem) -> np.ndarray:
    """(N+1, 14) target parameters P_k of every knot (see module docstring)."""
    P = np.zeros((pb.knots + 1, NP))
    P[:, _P_ROT] = np.eye(3).ravel()
    for t in pb.targets:
        k = t.knot(pb.horizon, pb.knots)
        P[k, _P_POS] = t.position
        P[k, _P_SP] = np.sqrt(t.weight_position)
        if t.orientation is not None:
            P[k, _P_ROT] = np.asarray(t.orientation, dtype=float).ravel()
            P[k, _P_SR] = np.sqrt(t.weight_orientation)
    return P


def ee_residual(pb: Problem, q, P):
    """r_ee(q, P): weighted end-effector position and orientation errors (12)."""
    R_I_ee, p_ee_I = pb.vehicle.ee_pose(q)
    R_star = ca.reshape(P[_P_ROT], 3, 3).T
    dR = ca.vec((R_I_ee - R_star).T)
    return ca.vertcat(P[_P_SP] * (p_ee_I - P[_P_POS]), P[_P_SR] * dR)


def _running(pb: Problem, x, u, dt, P):
    w: Weights = pb.weights
    veh, act = pb.vehicle, pb.actuation
    u_h = ca.DM(hover(veh, act))
    f, tau = act.thrust, act.torque
    nq = veh.nq
    parts = [ca.sqrt(w.thrust * dt) * (u[f] - u_h[f]),
             ca.sqrt(w.torque * dt) * (u[tau] - u_h[tau]),
             ca.sqrt(w.velocity * dt) * x[nq:]]
    if w.acceleration > 0:
        acc = acceleration(veh, act)(x[:nq], x[nq:], u)
        parts.append(ca.sqrt(w.acceleration * dt) * acc)
    parts.append(ee_residual(pb, x[:nq], P))
    return ca.vertcat(*parts)


@lru_cache(maxsize=32)
def running_residual(pb: Problem) -> ca.Function:
    """r_run(x, u, dt, P) as an SX Function."""
    x, u = ca.SX.sym("x", pb.vehicle.nx), ca.SX.sym("u", pb.actuation.nu)
    dt, P = ca.SX.sym("dt"), ca.SX.sym("P", NP)
    return ca.Function("r_run", [x, u, dt, P], [_running(pb, x, u, dt, P)],
                       ["x", "u", "dt", "P"], ["r"])


@lru_cache(maxsize=32)
def terminal_residual(pb: Problem) -> ca.Function:
    """r_term(x, P) as an SX Function."""
    nq = pb.vehicle.nq
    x, P = ca.SX.sym("x", pb.vehicle.nx), ca.SX.sym("P", NP)
    r = ca.vertcat(np.sqrt(pb.weights.final_velocity) * x[nq:], ee_residual(pb, x[:nq], P))
    return ca.Function("r_term", [x, P], [r], ["x", "P"], ["r"])
