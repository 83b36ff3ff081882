"""The free-flyer configuration space of the OCP.

:func:`integrate` and the quaternion helpers come from :mod:`qm_pin.model.lie` (one home, shared
with the simulator's plant): unit quaternion kept exactly, smooth derivatives at zero
rotation; :func:`tangent_map`, :func:`configuration_rate` and :func:`normalize` too; sizes of
the base come from :data:`BASE_NQ` and :data:`BASE_NV`.

:func:`difference` is the exact inverse of :func:`integrate`: ``difference(q0, q1) = q1 (-)
q0``, the tangent dq with ``q1 = q0 (+) dq``.  ``integrate`` composes the base pose with the
SE(3) exponential of a body twist (M+ = M exp6(nu)); its inverse is the SE(3) logarithm of
the relative pose

    q1 (-) q0 = log6(M_0^-1 M_1),   log6(R, p) = (V(w)^-1 p, w),  w = log3(R),
    V(w)^-1 = I - [w]x / 2 + c(t) [w]x^2,   c(t) = (1 - t sin t / (2 (1 - cos t))) / t^2,

with the joints Euclidean.  The optimisers write their shooting gaps as ``F(x_k, u_k) (-)
x_{k+1}`` (:mod:`ocp.stage`).  Every coefficient uses |w|^2 and Taylor series near zero
(CasADi ``if_else``), so first and second derivatives are finite at zero rotation (a closed
gap).
"""

from __future__ import annotations

import casadi as ca

from qm_pin.model.lie import (BASE_NQ, BASE_NV, configuration_rate, euler_zyx_deg, integrate,
                              normalize, quat_exp, quat_multiply, quat_to_R, se3_integrate,
                              tangent_map)

__all__ = ["BASE_NQ", "BASE_NV", "configuration_rate", "difference", "euler_zyx_deg",
           "integrate", "log3_quat", "normalize", "quat_exp", "quat_multiply", "quat_to_R",
           "se3_difference", "se3_integrate", "tangent_map"]

#: Below this |w|^2 (rad^2) the coefficients of the logarithm use their Taylor series.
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


def difference(q0, q1):
    """Tangent dq (nv) with ``q1 = integrate(q0, dq)``: SE(3) base, Euclidean joints."""
    return ca.vertcat(se3_difference(q0[0:BASE_NQ], q1[0:BASE_NQ]), q1[BASE_NQ:] - q0[BASE_NQ:])
