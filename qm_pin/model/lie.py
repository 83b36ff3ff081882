"""The free-flyer configuration space, one home for the simulator's plant and the OCP.

Pinocchio's free-flyer convention (docs/conventions.md): ``q = [p_I (3), quat (x, y, z, w),
joints]`` and a velocity ``nu = [v_B, w_B, joint rates]`` (base twist in the body frame B).
``pin.integrate(q, nu)`` composes the pose with the SE(3) exponential of the body twist:

    M+ = M exp6(nu),   exp6(v, w) = (exp3(w), V(w) v),
    V(w) = I + (1 - cos t)/t^2 [w]x + (t - sin t)/t^3 [w]x^2,   t = |w|.

Two CasADi forms of it: :func:`integrate` (the OCP's: unit quaternion exactly, Taylor series
below |w|^2 = 1e-8 so every derivative is finite at zero rotation) and
:func:`integrate_pinocchio` (the simulator's: Pinocchio's own first-order renormalisation and
series, equal to pin.integrate to 1e-9).  The joints after the base are Euclidean one-dof
joints (q+ = q + dth).  Quaternion, rotation and Euler-angle helpers (numpy and CasADi) live
here too.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from . import _math as M

#: Below this |w|^2 (rad^2) the sinc-like coefficients use their Taylor series.
_SMALL_T2 = 1e-8


def _kind(x) -> type:
    """ca.SX or ca.MX, the symbolic type of ``x``."""
    return ca.SX if isinstance(x, ca.SX) else ca.MX


def _coefficients(t2):
    """(sin t / t, (1 - cos t)/t^2, (t - sin t)/t^3) of t^2, smooth at t = 0."""
    t = ca.sqrt(ca.fmax(t2, _SMALL_T2))
    small = t2 < _SMALL_T2
    c0 = ca.if_else(small, 1 - t2 / 6 + t2 * t2 / 120, ca.sin(t) / t)
    c1 = ca.if_else(small, 0.5 - t2 / 24 + t2 * t2 / 720, (1 - ca.cos(t)) / t2)
    c2 = ca.if_else(small, 1.0 / 6 - t2 / 120 + t2 * t2 / 5040, (t - ca.sin(t)) / (t2 * t))
    return c0, c1, c2


def quat_multiply(a, b):
    """Hamilton product a * b of quaternions stored (x, y, z, w)."""
    av, aw = a[0:3], a[3]
    bv, bw = b[0:3], b[3]
    vec = aw * bv + bw * av + ca.cross(av, bv)
    return ca.vertcat(vec, aw * bw - ca.dot(av, bv))


def quat_exp(w):
    """Unit quaternion (x, y, z, w) of the rotation vector ``w`` (rad): exp3 of eq. above."""
    t2 = ca.dot(w, w)
    half_t2 = t2 / 4
    th = ca.sqrt(ca.fmax(half_t2, _SMALL_T2))
    small = half_t2 < _SMALL_T2
    sinc_half = ca.if_else(small, 1 - half_t2 / 6 + half_t2 * half_t2 / 120, ca.sin(th) / th)
    cos_half = ca.if_else(small, 1 - half_t2 / 2 + half_t2 * half_t2 / 24, ca.cos(th))
    return ca.vertcat(0.5 * sinc_half * w, cos_half)


def quat_to_R(quat):
    """Rotation matrix R_IB of a unit quaternion (x, y, z, w) (numpy or CasADi)."""
    return M.quat_to_R(quat[0], quat[1], quat[2], quat[3])


def se3_integrate(q, nu):
    """q (+) nu for the 7-vector base pose q = [p_I, quat] and body twist nu = [v_B, w_B].

    ``p+ = p + R_IB V(w) v_B``, ``quat+ = quat * exp3(w)`` (= pin.integrate on a free flyer).
    """
    v_B, w_B = nu[0:3], nu[3:6]
    _, c1, c2 = _coefficients(ca.dot(w_B, w_B))
    wx = ca.skew(w_B)
    V = _kind(nu).eye(3) + c1 * wx + c2 * ca.mtimes(wx, wx)
    R_IB = quat_to_R(q[3:7])
    p_I = q[0:3] + ca.mtimes(R_IB, ca.mtimes(V, v_B))
    return ca.vertcat(p_I, quat_multiply(q[3:7], quat_exp(w_B)))


#: The free flyer's share of q = [p_I (3), quat (4), joints] and v = [v_B, w_B, joint rates].
BASE_NQ, BASE_NV = 7, 6


def integrate(q, dq):
    """Configuration q (+) tangent dq: SE(3) free-flyer base, Euclidean joints after it.

    The sizes come from ``q`` (7 + n_j) and ``dq`` (6 + n_j).
    """
    return ca.vertcat(se3_integrate(q[0:BASE_NQ], dq[0:BASE_NV]), q[BASE_NQ:] + dq[BASE_NV:])


def configuration_rate(q, v):
    """dq/dt on the ambient configuration vector (p_I' = R_IB v_B, quat' = quat (0, w_B) / 2)."""
    R_IB = quat_to_R(q[3:BASE_NQ])
    quat_dot = 0.5 * quat_multiply(q[3:BASE_NQ], ca.vertcat(v[3:BASE_NV], 0))
    return ca.vertcat(ca.mtimes(R_IB, v[0:3]), quat_dot, v[BASE_NV:])


def normalize(q):
    """q with its base quaternion renormalised (after an ambient RK4 step)."""
    quat = q[3:BASE_NQ]
    return ca.vertcat(q[0:3], quat / ca.norm_2(quat), q[BASE_NQ:])


def tangent_map(q, nv: int | None = None):
    """ndx x nx matrix T(x) mapping an ambient state change d(q, v) to the tangent at x.

    ``nv`` (the velocity size) defaults to ``nq - 1`` (free flyer + one-dof joints).  First
    order of ``x (-) x_ref``: position ``dv_B = R_IB^T dp_I``; rotation
    ``dw_B = 2 vec(quat^* * dquat)`` (unit quaternion); joints and velocities unchanged.
    """
    nq = q.shape[0]
    nv = nq - 1 if nv is None else nv
    nj = nq - BASE_NQ
    R_IB = quat_to_R(q[3:BASE_NQ])
    x, y, z, w = q[3], q[4], q[5], q[6]
    # 2 vec(conj(quat) * dquat) as a linear map of dquat = (dx, dy, dz, dw)
    Q = 2 * ca.vertcat(ca.horzcat(w, z, -y, -x),
                       ca.horzcat(-z, w, x, -y),
                       ca.horzcat(y, -x, w, -z))
    kind = _kind(q)
    T = kind.zeros(2 * nv, nq + nv)
    T[0:3, 0:3] = R_IB.T
    T[3:BASE_NV, 3:BASE_NQ] = Q
    if nj:
        T[BASE_NV:nv, BASE_NQ:nq] = kind.eye(nj)
    T[nv:, nq:] = kind.eye(nv)
    return T


def _series(theta2, c0: float, c1: float, c2: float, exact):
    """``exact`` where theta^2 >= 1e-4, else its Taylor series c0 + c1 th^2 + c2 th^4."""
    taylor = c0 + theta2 * (c1 + theta2 * c2)
    return ca.if_else(theta2 < 1e-4, taylor, exact)


def integrate_pinocchio(q, dq):
    """pin.integrate of the free flyer + one-dof joints, in CasADi (the simulator's form).

    ``q+ = q (+) dq``: base pose ``M0 exp6(dq[:6])`` (dq in the body frame, like v), the
    quaternion as ``quat0 * exp(w/2)`` with Pinocchio's first-order renormalisation; joints
    added.
    """
    v_lin, w = dq[0:3], dq[3:BASE_NV]
    th2 = ca.dot(w, w)
    th = ca.sqrt(th2)
    A = _series(th2, 0.5, -1.0 / 48.0, 1.0 / 3840.0, ca.sin(th / 2) / th)
    B = _series(th2, 0.5, -1.0 / 24.0, 1.0 / 720.0, (1 - ca.cos(th)) / th2)
    C = _series(th2, 1.0 / 6.0, -1.0 / 120.0, 1.0 / 5040.0, (th - ca.sin(th)) / (th2 * th))
    cw = ca.cross(w, v_lin)
    t_B = v_lin + B * cw + C * ca.cross(w, cw)  # V(w) v_lin, SE(3) left Jacobian
    R0 = quat_to_R(q[3:BASE_NQ])
    p_next = q[0:3] + ca.mtimes(R0, t_B)
    quat = quat_multiply(q[3:BASE_NQ], ca.vertcat(A * w, ca.cos(th / 2)))
    quat = quat * (3.0 - ca.dot(quat, quat)) / 2.0  # pinocchio firstOrderNormalize
    return ca.vertcat(p_next, quat, q[BASE_NQ:] + dq[BASE_NV:])


def euler_zyx_deg(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw), degrees, of base quaternions: rows of ``q`` with
    the quaternion (x, y, z, w) at q[:, 3:7] (numpy)."""
    x, y, z, w = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
    phi = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    psi = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(np.c_[phi, theta, psi])
