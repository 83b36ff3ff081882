"""The paper's hand-derived model (Section II.B, eqs. 6-47), written once for numpy and CasADi.

Two pieces, composed as in the paper's Fig. 3:

* :func:`arm_rnea` -- the recursive Newton-Euler algorithm of the two-link arm on the moving
  quadrotor (eqs. 6-36) and the wrench the arm exerts on the quadrotor (eqs. 37-39);
* the quadrotor's Newton-Euler equations (eqs. 42-47) with that wrench added, in two variants:

  - ``exact`` (:func:`inverse_dynamics_exact`): the body-frame Newton-Euler equations of the
    quadrotor, no small-angle assumption.  It equals Pinocchio's RNEA on the URDF to
    round-off (checked by ``qm-pin validate``);
  - ``paper`` (:func:`inverse_dynamics_paper`): eqs. (42-47) as the paper states them, with
    Euler-angle rates taken as body rates ("small variations in the three angles").

Misprints of the printed equations are corrected; each one can be switched back on with a
:class:`Misprints` flag, which is how ``qm-pin validate`` measures the error each makes.
Link 0 (the rod from the body CoM to joint 1) is part of the base (docs/conventions.md); its
inertial and gravity wrench is added to the arm's wrench on the quadrotor, which the paper's
eq. (38) leaves out.

Conventions (docs/conventions.md): vectors named ``*_B`` are in the body frame B, ``*_I`` in the
inertial frame; ``g_I = (0, 0, -g)``; DH frames 0, 1, 2 as in :mod:`qm_pin.model.kinematics`.
Units SI (m, s, rad, N, N m).  All functions accept numpy arrays or CasADi SX/MX.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from . import _math as M
from ..infra.checks import instance, vector
from .kinematics import A_0B, A_10, A_21, DH_THETA1_OFFSET, R_IB_from_euler
from .params import Params

__all__ = ["CORRECTED", "Misprints", "arm_rnea", "interaction_wrench_exact",
           "interaction_wrench_paper", "inverse_dynamics_exact", "inverse_dynamics_paper",
           "quadrotor_wrench_exact", "split_q"]


@dataclass(frozen=True)
class Misprints:
    """Equations of the paper to evaluate *as printed* (all False: the corrected model).

    Each flag restores one printed form, so its error can be measured against Pinocchio.
    """

    eq7_missing_dot: bool = False  #: eq. 7 prints w_dot_0 = R_B^0 v_2 (no dot on v_2)
    eq12_missing_dot: bool = False  #: eq. 12 prints z th_dot_i where z th_ddot_i is right
    eq19_gravity_term: bool = False  #: eq. 19 subtracts m_i g^i (a force) from a moment
    eq20_no_rotation: bool = False  #: eq. 20 prints R_{i-1}^{i-1} (identity) for R_i^{i-1}
    eq23_sign: bool = False  #: eq. 23 prints r_1^1 = (0, -L1, 0); frame 1 has it at +L1 y_1
    eq28_gravity_frame: bool = False  #: eq. 28 labels g^I = (0,0,-g) as g^1 (frame 1)
    eq33_link1_axis: bool = False  #: eq. 33 gives link 1 diag(0,1,1); its rod lies along y_1
    eq38_sign: bool = False  #: eq. 38 has no minus: it gives the quadrotor's wrench on the arm
    link0_omitted: bool = False  #: eqs. 38, 42-47 leave out link 0 (m0 of Table II)

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]


#: The corrected model: no printed form restored.
CORRECTED = Misprints()
_E3 = (0.0, 0.0, 1.0)


def _rod_inertia(p: Params, mass: float, length: float, axis: int):
    """Slender-rod inertia about its CoM (eq. 33): m L^2/12 off-axis, tiny on ``axis``."""
    d = [mass * length ** 2 / 12.0] * 3
    d[axis] = p.rod_axial_inertia
    return M.diag3(*d)


def arm_rnea(p: Params, R_IB, w_B, a_B, dw_B, th, dth, ddth, mp: Misprints = CORRECTED):
    """Recursive Newton-Euler of the arm on the moving base, eqs. (6)-(39).

    Args:
        R_IB: body-to-inertial rotation (3x3).
        w_B: body angular velocity in B (the paper's v_2), rad/s.
        a_B: linear acceleration of the body origin (CoM) in B, m/s^2: R_IB^T d^2/dt^2 p_B_I
            (the paper's v_1 dot, read as the classical acceleration).
        dw_B: body angular acceleration in B, rad/s^2.
        th, dth, ddth: joint angles (as in docs/conventions.md), rates and accelerations (2 each).

    Returns:
        ``(tau, F_mq_B, M_mq_B)``: joint torques ``(T_m1, T_m2)`` (eqs. 35-36) in N m, and
        the wrench that the arm (links 0, 1, 2) exerts on the quadrotor, in B, about the
        body CoM (eq. 38 with its sign corrected, plus link 0), in N and N m.
    """
    g_I = M.vec(0.0, 0.0, -p.g)
    R_BI = M.T(R_IB)
    g_B = M.mv(R_BI, g_I)
    # Frame 0 at joint 1, fixed in B (eq. 3); base motion mapped into it, eqs. (6)-(10).
    R_B0, p_B0 = A_0B(p)
    R_0B = M.T(R_B0)
    w0 = M.mv(R_0B, w_B)  # eq. 6
    dw0 = M.mv(R_0B, w_B if mp.eq7_missing_dot else dw_B)  # eq. 7
    r0 = M.mv(R_0B, p_B0)  # eq. 8: (0, -L0, 0)
    dV0 = M.mv(R_0B, a_B) + M.cross(dw0, r0) + M.cross(w0, M.cross(w0, r0))  # eq. 10

    # Link data, eqs. (22)-(27), (33).
    R01, _ = A_10(p, th[0] + DH_THETA1_OFFSET)
    R12, _ = A_21(p, th[1])
    r = [M.vec(0.0, -p.L1 if mp.eq23_sign else p.L1, 0.0), M.vec(p.L2, 0.0, 0.0)]
    rc = [M.vec(0.0, -p.L1 / 2, 0.0), M.vec(-p.L2 / 2, 0.0, 0.0)]
    I = [_rod_inertia(p, p.m1, p.L1, 0 if mp.eq33_link1_axis else 1),
         _rod_inertia(p, p.m2, p.L2, 0)]
    mass = [p.m1, p.m2]
    R_prev = [R01, R12]  # R_i^{i-1}
    z = M.vec(*_E3)

    # Forward recursion, eqs. (11)-(17).
    w, dw, dV = w0, dw0, dV0
    R_iI = M.mv(M.T(R01), M.mv(R_0B, R_BI))  # eq. 31
    W, DW, F, N, G = [], [], [], [], []
    for i in range(2):
        Rt = M.T(R_prev[i])  # R_{i-1}^i
        acc_joint = dth[i] if mp.eq12_missing_dot else ddth[i]
        w_new = M.mv(Rt, w + dth[i] * z)  # eq. 11
        dw = M.mv(Rt, dw + acc_joint * z + M.cross(w, dth[i] * z))  # eq. 12
        w = w_new
        dV = M.mv(Rt, dV) + M.cross(dw, r[i]) + M.cross(w, M.cross(w, r[i]))  # eq. 14
        dVc = dV + M.cross(dw, rc[i]) + M.cross(w, M.cross(w, rc[i]))  # eq. 15
        F.append(-mass[i] * dVc)  # eq. 16
        N.append(-M.mv(I[i], dw) - M.cross(w, M.mv(I[i], w)))  # eq. 17
        if i == 1:
            R_iI = M.mv(M.T(R12), R_iI)  # eq. 32
        if mp.eq28_gravity_frame and i == 0:
            G.append(g_I)  # eq. 28 read literally: (0, 0, -g) in frame 1
        else:
            G.append(M.mv(R_iI, g_I))  # eqs. 29-30
        W.append(w)
        DW.append(dw)

    # Backward recursion, eqs. (18)-(21), (34).
    f_next = M.vec(0.0, 0.0, 0.0)  # f_{3,2}^2 (eq. 34)
    n_next = M.vec(0.0, 0.0, 0.0)
    tau = [None, None]
    for i in (1, 0):
        f = f_next - mass[i] * G[i] - F[i]  # eq. 18
        n = n_next + M.cross(r[i] + rc[i], f) - M.cross(rc[i], f_next) - N[i]  # eq. 19
        if mp.eq19_gravity_term:
            n = n - mass[i] * G[i]
        # eqs. 20-21: into frame i-1, where joint i's axis is z_{i-1}
        f_prev = f if mp.eq20_no_rotation else M.mv(R_prev[i], f)
        n_prev = M.mv(R_prev[i], n)
        friction = (p.b1, p.b2)[i] * dth[i]
        tau[i] = M.dot(n_prev, z) + friction  # eqs. 35-36
        f_next, n_next = f_prev, n_prev
    f10_0, n10_0 = f_next, n_next  # wrench of link 0 on link 1 at O_0, in frame 0

    # Wrench of the arm on the quadrotor, eq. (38): the reaction of f_{1,0}, n_{1,0}.
    f10_B = M.mv(R_B0, f10_0)
    n10_B = M.mv(R_B0, n10_0)
    sign = 1.0 if mp.eq38_sign else -1.0
    F_mq_B = sign * f10_B
    M_mq_B = sign * (M.cross(p_B0, f10_B) + n10_B)
    if not mp.link0_omitted:
        F0, M0 = _link0_load(p, w_B, a_B, dw_B, g_B)
        F_mq_B = F_mq_B - F0
        M_mq_B = M_mq_B - M0
    return M.concat(tau[0], tau[1]), F_mq_B, M_mq_B


def _link0_load(p: Params, w_B, a_B, dw_B, g_B):
    """Wrench (in B, about the CoM) that the quadrotor must apply to move rod 0 rigidly."""
    c0 = M.vec(0.0, 0.0, -p.L0 / 2)
    I0 = _rod_inertia(p, p.m0, p.L0, 2)
    a_c0 = a_B + M.cross(dw_B, c0) + M.cross(w_B, M.cross(w_B, c0))
    f0 = p.m0 * (a_c0 - g_B)
    n0 = M.mv(I0, dw_B) + M.cross(w_B, M.mv(I0, w_B)) + M.cross(c0, f0)
    return f0, n0


def quadrotor_wrench_exact(p: Params, R_IB, w_B, a_B, dw_B, F_mq_B, M_mq_B):
    """Body wrench (in B, about the CoM) the rotors must supply, exact Newton-Euler.

    f_B = m (a_B - g_B) - F_mq_B          (eqs. 42-44 in B; a_B classical acceleration)
    n_B = I_f dw_B + w_B x I_f w_B - M_mq_B (eqs. 45-47 with body rates, no small angles)
    """
    g_B = M.mv(M.T(R_IB), M.vec(0.0, 0.0, -p.g))
    I_f = M.diag3(p.Ix, p.Iy, p.Iz)
    f_B = p.m * (a_B - g_B) - F_mq_B
    n_B = M.mv(I_f, dw_B) + M.cross(w_B, M.mv(I_f, w_B)) - M_mq_B
    return f_B, n_B


def _checked(p, **arrays):
    """The entry checks of the public functions: ``p`` a Params, each array of its length
    (numbers or CasADi expressions); InputError/InputTypeError naming the argument."""
    instance("p", p, Params, "a qm_pin.model.params.Params")
    return [vector(name, value, n, symbolic=True) for name, (value, n) in arrays.items()]


def split_q(q):
    """(p_B_I, R_IB, th) of a Pinocchio configuration [x y z qx qy qz qw th1 th2]."""
    return M.concat(q[0], q[1], q[2]), M.quat_to_R(q[3], q[4], q[5], q[6]), [q[7], q[8]]


def inverse_dynamics_exact(p: Params, q, v, a, mp: Misprints = CORRECTED):
    """Generalised forces tau (8) for (q, v, a) in Pinocchio's free-flyer convention.

    ``tau = [f_B (3), n_B (3), T_m1, T_m2]``: the body wrench in B about the CoM and the
    joint torques; equals ``pinocchio.rnea(model, data, q, v, a)`` when b1 = b2 = 0.
    ``v[:3]``, ``a[:3]`` are Pinocchio's body-frame linear velocity and its (spatial)
    derivative; the classical acceleration of the CoM is ``a_B = a[:3] + w_B x v[:3]``.
    """
    q, v, a = _checked(p, q=(q, 9), v=(v, 8), a=(a, 8))
    _, R_IB, th = split_q(q)
    v_B, w_B = M.concat(v[0], v[1], v[2]), M.concat(v[3], v[4], v[5])
    dw_B = M.concat(a[3], a[4], a[5])
    a_B = M.concat(a[0], a[1], a[2]) + M.cross(w_B, v_B)
    tau_arm, F_mq, M_mq = arm_rnea(p, R_IB, w_B, a_B, dw_B, th, [v[6], v[7]], [a[6], a[7]], mp)
    f_B, n_B = quadrotor_wrench_exact(p, R_IB, w_B, a_B, dw_B, F_mq, M_mq)
    return M.concat(f_B, n_B, tau_arm)


def interaction_wrench_exact(p: Params, q, v, a):
    """[F_mq_B, M_mq_B] (6): wrench of the arm on the quadrotor, in B about the CoM."""
    q, v, a = _checked(p, q=(q, 9), v=(v, 8), a=(a, 8))
    _, R_IB, th = split_q(q)
    v_B, w_B = M.concat(v[0], v[1], v[2]), M.concat(v[3], v[4], v[5])
    a_B = M.concat(a[0], a[1], a[2]) + M.cross(w_B, v_B)
    _, F_mq, M_mq = arm_rnea(p, R_IB, w_B, a_B, M.concat(a[3], a[4], a[5]), th,
                             [v[6], v[7]], [a[6], a[7]])
    return M.concat(F_mq, M_mq)


def inverse_dynamics_paper(p: Params, x, xd, xdd, mp: Misprints = CORRECTED):
    """The paper's model in its own coordinates, eqs. (38)-(47) with the arm of (6)-(36).

    Coordinates ``x = [X, Y, Z, phi, theta, psi, th1, th2]`` (inertial position, ZYX Euler
    angles, joints), rates ``xd`` and accelerations ``xdd``.  Small-angle reading of
    eqs. (45-47): Euler rates and accelerations stand for body rates and accelerations.

    Returns ``[F_I (3), M_B (3), T_m1, T_m2]``: the rotor force the motion needs in I
    (eqs. 42-44: ``m Xdd = F_I + F_mq_I - m g e_z``), the body moment (eqs. 45-47, without
    rotor gyroscopic terms, which belong to the actuation) and the joint torques.
    """
    x, xd, xdd = _checked(p, x=(x, 8), xd=(xd, 8), xdd=(xdd, 8))
    R_IB = R_IB_from_euler(x[3], x[4], x[5])
    eta_d = M.concat(xd[3], xd[4], xd[5])  # taken as w_B
    eta_dd = M.concat(xdd[3], xdd[4], xdd[5])  # taken as dw_B
    a_I = M.concat(xdd[0], xdd[1], xdd[2])
    a_B = M.mv(M.T(R_IB), a_I)
    tau_arm, F_mq, M_mq = arm_rnea(p, R_IB, eta_d, a_B, eta_dd, [x[6], x[7]],
                                   [xd[6], xd[7]], [xdd[6], xdd[7]], mp)
    F_mq_I = M.mv(R_IB, F_mq)  # eq. 39
    F_I = p.m * a_I + M.vec(0.0, 0.0, p.m * p.g) - F_mq_I  # eqs. 42-44
    pd, td, sd = xd[3], xd[4], xd[5]
    M_B = M.concat(p.Ix * xdd[3] - td * sd * (p.Iy - p.Iz),  # eq. 45
                   p.Iy * xdd[4] - pd * sd * (p.Iz - p.Ix),  # eq. 46
                   p.Iz * xdd[5] - pd * td * (p.Ix - p.Iy)) - M_mq  # eq. 47
    return M.concat(F_I, M_B, tau_arm)


def interaction_wrench_paper(p: Params, x, xd, xdd):
    """[F_mq_I (3), M_mq_B (3)] of the paper's model (eqs. 38-39), its small-angle reading."""
    x, xd, xdd = _checked(p, x=(x, 8), xd=(xd, 8), xdd=(xdd, 8))
    R_IB = R_IB_from_euler(x[3], x[4], x[5])
    a_B = M.mv(M.T(R_IB), M.concat(xdd[0], xdd[1], xdd[2]))
    _, F_mq, M_mq = arm_rnea(p, R_IB, M.concat(xd[3], xd[4], xd[5]), a_B,
                             M.concat(xdd[3], xdd[4], xdd[5]), [x[6], x[7]],
                             [xd[6], xd[7]], [xdd[6], xdd[7]])
    return M.concat(M.mv(R_IB, F_mq), M_mq)
