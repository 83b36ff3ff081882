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

from qm_pin.kinematics import ee_pose_I_from_q

from .model import NQ, NU, NX, acceleration_function, hover_controls
from .problem import Problem, Weights

NP = 14  #: length of a knot's target parameters P_k


def knot_parameters(pb: Problem) -> np.ndarray:
    """(N+1, 14) target parameters P_k of every knot (see module docstring)."""
    P = np.zeros((pb.knots + 1, NP))
    P[:, 4:13] = np.eye(3).ravel()
    for t in pb.targets:
        k = t.knot(pb.horizon, pb.knots)
        P[k, 0:3] = t.position
        P[k, 3] = np.sqrt(t.weight_position)
        if t.orientation is not None:
            P[k, 4:13] = np.asarray(t.orientation, dtype=float).ravel()
            P[k, 13] = np.sqrt(t.weight_orientation)
    return P


def ee_residual(pb: Problem, q, P):
    """r_ee(q, P): weighted end-effector position and orientation errors (12)."""
    R_I_ee, p_ee_I = ee_pose_I_from_q(pb.params, q)
    R_star = ca.reshape(P[4:13], 3, 3).T
    dR = ca.reshape((R_I_ee - R_star).T, 9, 1)
    return ca.vertcat(P[3] * (p_ee_I - P[0:3]), P[13] * dR)


def _running(pb: Problem, x, u, dt, P):
    w: Weights = pb.weights
    u_h = ca.DM(hover_controls(pb.params))
    parts = [ca.sqrt(w.thrust * dt) * (u[0:4] - u_h[0:4]),
             ca.sqrt(w.torque * dt) * (u[4:6] - u_h[4:6]),
             ca.sqrt(w.velocity * dt) * x[NQ:]]
    if w.acceleration > 0:
        acc = acceleration_function(pb.params)(x[:NQ], x[NQ:], u)
        parts.append(ca.sqrt(w.acceleration * dt) * acc)
    parts.append(ee_residual(pb, x[:NQ], P))
    return ca.vertcat(*parts)


@lru_cache(maxsize=32)
def running_residual(pb: Problem) -> ca.Function:
    """r_run(x, u, dt, P) as an SX Function."""
    x, u, dt, P = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("dt"), ca.SX.sym("P", NP)
    return ca.Function("r_run", [x, u, dt, P], [_running(pb, x, u, dt, P)],
                       ["x", "u", "dt", "P"], ["r"])


@lru_cache(maxsize=32)
def terminal_residual(pb: Problem) -> ca.Function:
    """r_term(x, P) as an SX Function."""
    x, P = ca.SX.sym("x", NX), ca.SX.sym("P", NP)
    r = ca.vertcat(np.sqrt(pb.weights.final_velocity) * x[NQ:], ee_residual(pb, x[:NQ], P))
    return ca.Function("r_term", [x, P], [r], ["x", "P"], ["r"])
