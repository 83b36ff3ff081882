"""The inverse of the free-flyer retraction of :mod:`ocp.lie`: ``difference(x, y) = y (-) x``.

``ocp.lie.integrate`` composes the base pose with the SE(3) exponential of a body twist
(M+ = M exp6(nu)); its exact inverse is the SE(3) logarithm of the relative pose

    y (-) x = log6(M_x^-1 M_y),   log6(R, p) = (V(w)^-1 p, w),  w = log3(R),
    V(w)^-1 = I - [w]x / 2 + c(t) [w]x^2,   c(t) = (1 - t sin t / (2 (1 - cos t))) / t^2,

with joints and velocities Euclidean.  The constrained solver writes its shooting gaps as
``x_{k+1} (-) F(x_k, u_k)`` so that the gap is exactly linear in the tangent step of
x_{k+1} and the Newton step's curvature stays inside one stage.  Every coefficient uses
|w|^2 and Taylor series near zero (CasADi ``if_else``), so first and second derivatives are
finite at zero rotation (a closed gap).  (To move into the Lie module of ``ocp``.)
"""

from __future__ import annotations

import casadi as ca

from ..lie import BASE_NQ, quat_multiply, quat_to_R

_SMALL = 1e-8


def log3_quat(quat):
    """Rotation vector w (rad) of a unit quaternion (x, y, z, w), |w| < pi."""
    q = ca.if_else(quat[3] < 0, -quat, quat)
    v, s = q[0:3], q[3]
    n2 = ca.dot(v, v)
    x2 = n2 / (s * s)
    n = ca.sqrt(ca.fmax(n2, _SMALL))
    small = n2 < _SMALL
    # 2 atan2(n, s) / n; Taylor of 2 atan(x) / (x s) with x = n / s
    coef = ca.if_else(small, (2 / s) * (1 - x2 / 3 + x2 * x2 / 5), 2 * ca.atan2(n, s) / n)
    return coef * v


def _v_inverse(w):
    t2 = ca.dot(w, w)
    t = ca.sqrt(ca.fmax(t2, _SMALL))
    c = ca.if_else(t2 < _SMALL, 1.0 / 12 + t2 / 720 + t2 * t2 / 30240,
                   (1 - t * ca.sin(t) / (2 * (1 - ca.cos(t)))) / t2)
    wx = ca.skew(w)
    kind = ca.SX if isinstance(w, ca.SX) else ca.MX
    return kind.eye(3) - 0.5 * wx + c * ca.mtimes(wx, wx)


def se3_difference(qa, qb):
    """Body twist nu with qb = qa (+) nu (7-vector poses [p_I, quat])."""
    R_a = quat_to_R(qa[3:7])
    conj_a = ca.vertcat(-qa[3:6], qa[6])
    w = log3_quat(quat_multiply(conj_a, qb[3:7]))
    p_rel = ca.mtimes(R_a.T, qb[0:3] - qa[0:3])
    return ca.vertcat(ca.mtimes(_v_inverse(w), p_rel), w)


def difference(nq: int, x, y):
    """y (-) x for states (q, v) with a free-flyer base in q[:BASE_NQ] and nq configuration
    entries (joints and velocities Euclidean): the ndx = 2 nv tangent vector."""
    b = BASE_NQ
    return ca.vertcat(se3_difference(x[0:b], y[0:b]), y[b:nq] - x[b:nq], y[nq:] - x[nq:])
