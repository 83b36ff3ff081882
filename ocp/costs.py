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

from . import stage
from .model import hover
from .problem import Problem, Weights
from .stage import step_function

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


def ee_terms(P) -> list:
    """The end-effector target terms of a knot: position and orientation (12 rows)."""
    R_star = ca.reshape(P[_P_ROT], 3, 3).T
    return [stage.EePosition(P[_P_SP], target=P[_P_POS]),
            stage.EeOrientation(P[_P_SR], target=R_star)]


def running_terms(pb: Problem, dt, P) -> list:
    """The running cost terms of :func:`running_residual` (module docstring)."""
    w: Weights = pb.weights
    veh, act = pb.vehicle, pb.actuation
    u_h = ca.DM(hover(veh, act))
    f, tau = act.thrust, act.torque
    terms = [stage.ControlRegularization(ca.sqrt(w.thrust * dt), reference=u_h[f], rows=f),
             stage.ControlRegularization(ca.sqrt(w.torque * dt), reference=u_h[tau], rows=tau),
             stage.Velocity(ca.sqrt(w.velocity * dt))]
    if w.acceleration > 0:
        terms.append(stage.Acceleration(ca.sqrt(w.acceleration * dt)))
    return terms + ee_terms(P)


@lru_cache(maxsize=32)
def running_residual(pb: Problem) -> ca.Function:
    """r_run(x, u, dt, P) as an SX Function."""
    x, u = ca.SX.sym("x", pb.vehicle.nx), ca.SX.sym("u", pb.actuation.nu)
    dt, P = ca.SX.sym("dt"), ca.SX.sym("P", NP)
    r = stage.residual(running_terms(pb, dt, P), stage.Point(pb.vehicle, pb.actuation, x, u))
    return ca.Function("r_run", [x, u, dt, P], [r], ["x", "u", "dt", "P"], ["r"])


@lru_cache(maxsize=32)
def terminal_residual(pb: Problem) -> ca.Function:
    """r_term(x, P) as an SX Function."""
    x, P = ca.SX.sym("x", pb.vehicle.nx), ca.SX.sym("P", NP)
    terms = [stage.Velocity(np.sqrt(pb.weights.final_velocity))] + ee_terms(P)
    r = stage.residual(terms, stage.Point(pb.vehicle, pb.actuation, x))
    return ca.Function("r_term", [x, P], [r], ["x", "P"], ["r"])


def stage_model(pb: Problem, n_extra: int = 0, n_extra_N: int = 0,
                **constraints) -> stage.StageModel:
    """The objective and dynamics of ``pb`` as a :class:`ocp.stage.StageModel`.

    Stage parameters p = (dt, P_k, extra (n_extra)), terminal pN = (P_N, extra (n_extra_N));
    ``constraints``: the StageModel's constraint Functions of (x, u, p) / (x, pN) and their
    row names.
    """
    x, u = ca.SX.sym("x", pb.vehicle.nx), ca.SX.sym("u", pb.actuation.nu)
    p, pN = ca.SX.sym("p", 1 + NP + n_extra), ca.SX.sym("pN", NP + n_extra_N)
    dt, Pk = p[0], p[1:1 + NP]
    F = step_function(pb.vehicle, pb.actuation, pb.step)
    fn = ca.Function
    return stage.vehicle_model(
        pb.vehicle, pb.actuation.nu,
        dynamics=fn("F", [x, u, p], [F(x, u, dt)]),
        running=fn("r", [x, u, p], [running_residual(pb)(x, u, dt, Pk)]),
        terminal=fn("rN", [x, pN], [terminal_residual(pb)(x, pN[:NP])]), **constraints)
