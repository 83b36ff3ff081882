"""Kinematics of the paper, Section II.A, in the convention of ``docs/conventions.md``.

Frames: inertial I (Z up), body B at the quadrotor CoM (x forward, y left, z up), the
Denavit-Hartenberg frames 0, 1, 2 of the arm (Fig. 2, Table I, eqs. 3-5).  Attitude as ZYX
Euler angles ``eta = (phi, theta, psi)``: ``R_IB = Rz(psi) Ry(theta) Rx(phi)`` maps B
coordinates to I coordinates (the paper's ``R_B^I``).

Every function runs on numpy numbers and on CasADi symbols (see :mod:`qm_pin.model._math`).
Functions named ``*_as_printed`` reproduce an equation exactly as the paper prints it, for
the errata report of :mod:`qm_pin.validation.hand_model`; the others are the corrected forms.
"""

from __future__ import annotations

import math

from . import _math as M
from .params import Params

#: Joint-1 offset between the paper's DH angle and the angle of docs/conventions.md:
#: the printed chain A_0^B A_1^0(th1 + offset) A_2^1(th2) gives the hanging home pose at
#: th1 = th2 = 0 (Table I's theta column is garbled in the paper).
DH_THETA1_OFFSET = -math.pi / 2


# ----------------------------------------------------------------------------- attitude
def R_IB_from_euler(phi, theta, psi):
    """R_IB = Rz(psi) Ry(theta) Rx(phi): body-to-inertial rotation (the paper's R_B^I)."""
    return M.mv(M.Rz(psi), M.mv(M.Ry(theta), M.Rx(phi)))


def R_BI_from_euler(phi, theta, psi):
    """Inertial-to-body rotation, eq. (1) corrected: R_I^B = R_IB^T."""
    return M.T(R_IB_from_euler(phi, theta, psi))


def R_BI_as_printed(phi, theta, psi):
    """Eq. (1) exactly as printed: entry (3,1) lacks the '+' between its two products."""
    C, S = M.cos, M.sin
    return M.mat([
        [C(psi) * C(theta), S(psi) * C(theta), -S(theta)],
        [-S(psi) * C(phi) + C(psi) * S(theta) * S(phi),
         C(psi) * C(phi) + S(psi) * S(theta) * S(phi), C(theta) * S(phi)],
        [S(psi) * S(phi) * C(psi) * S(theta) * C(phi),
         -C(psi) * S(phi) + S(psi) * S(theta) * C(phi), C(theta) * C(phi)],
    ])


def euler_rate_jacobian(phi, theta):
    """Eq. (2) corrected: w_B = J(eta) eta_dot, body angular velocity from ZYX Euler rates.

    J = [[1, 0, -s(theta)], [0, c(phi), c(theta)s(phi)], [0, -s(phi), c(theta)c(phi)]].
    """
    C, S = M.cos, M.sin
    return M.mat([
        [1, 0, -S(theta)],
        [0, C(phi), C(theta) * S(phi)],
        [0, -S(phi), C(theta) * C(phi)],
    ])


def euler_rate_jacobian_as_printed(phi, theta):
    """Eq. (2) as printed: entry (3,2) reads -S(theta) where -S(phi) is right."""
    C, S = M.cos, M.sin
    return M.mat([
        [1, 0, -S(theta)],
        [0, C(phi), C(theta) * S(phi)],
        [0, -S(theta), C(theta) * C(phi)],
    ])


def euler_rate_jacobian_dot(phi, theta, phi_dot, theta_dot):
    """d/dt J(eta): w_dot = J eta_ddot + J_dot eta_dot."""
    C, S = M.cos, M.sin
    return M.mat([
        [0, 0, -C(theta) * theta_dot],
        [0, -S(phi) * phi_dot,
         -S(theta) * S(phi) * theta_dot + C(theta) * C(phi) * phi_dot],
        [0, -C(phi) * phi_dot,
         -S(theta) * C(phi) * theta_dot - C(theta) * S(phi) * phi_dot],
    ])


# ----------------------------------------------------------------------------- DH chain
def A_0B(p: Params):
    """Eq. (3): pose of DH frame 0 (at joint 1, z0 = x_B) in B, as (R_B0, p_B0)."""
    R = M.mat([[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    return R, M.vec(0.0, 0.0, -p.L0)


def A_10(p: Params, th):
    """Eq. (4): pose of frame 1 in frame 0 for the DH angle ``th``, as (R_01, p_01)."""
    c, s = M.cos(th), M.sin(th)
    R = M.mat([[c, 0, -s], [s, 0, c], [0, -1, 0]])
    return R, M.vec(0.0, 0.0, -p.L1)


def A_21(p: Params, th):
    """Eq. (5): pose of frame 2 (the end effector) in frame 1, as (R_12, p_12)."""
    c, s = M.cos(th), M.sin(th)
    R = M.mat([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return R, M.vec(p.L2 * c, p.L2 * s, 0.0)


def compose(Ta, Tb):
    """(R_a, p_a) o (R_b, p_b)."""
    Ra, pa = Ta
    Rb, pb = Tb
    return M.mv(Ra, Rb), pa + M.mv(Ra, pb)


def arm_frames_B(p: Params, th1, th2):
    """Poses in B of DH frames 0, 1, 2 for the joint angles of docs/conventions.md.

    Returns ``[(R_B0, p_B0), (R_B1, p_B1), (R_B2, p_B2)]``; frame 2 is the end effector.
    """
    T0 = A_0B(p)
    T1 = compose(T0, A_10(p, th1 + DH_THETA1_OFFSET))
    T2 = compose(T1, A_21(p, th2))
    return [T0, T1, T2]


def ee_pose_B(p: Params, th1, th2):
    """End-effector pose in B from the DH chain (eqs. 3-5): (R_B_ee, p_ee_B)."""
    return arm_frames_B(p, th1, th2)[2]


def ee_pose_I(p: Params, p_B_I, R_IB, th1, th2):
    """End-effector pose in I: (R_I_ee, p_ee_I) = (R_IB R_B_ee, p_B_I + R_IB p_ee_B)."""
    R_B_ee, p_ee_B = ee_pose_B(p, th1, th2)
    return M.mv(R_IB, R_B_ee), p_B_I + M.mv(R_IB, p_ee_B)


def ee_pose_I_from_q(p: Params, q):
    """End-effector pose in I for a Pinocchio configuration q = [x y z qx qy qz qw th1 th2]."""
    R_IB = M.quat_to_R(q[3], q[4], q[5], q[6])
    return ee_pose_I(p, M.concat(q[0], q[1], q[2]), R_IB, q[7], q[8])


def com_B(p: Params, th1, th2):
    """Centre of mass of the whole system in B, m (body, link 0 and the two rods).

    Link CoMs: link 0 at (0, 0, -L0/2); link 1 at the middle of O_0 O_1; link 2 at the
    middle of O_1 O_2 (DH frames of eqs. 3-5).
    """
    (_, p0), (_, p1), (_, p2) = arm_frames_B(p, th1, th2)
    c0 = M.vec(0.0, 0.0, -p.L0 / 2)
    c1 = 0.5 * (p0 + p1)
    c2 = 0.5 * (p1 + p2)
    return (p.m0 * c0 + p.m1 * c1 + p.m2 * c2) / p.total_mass
