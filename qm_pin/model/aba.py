"""Featherstone's articulated-body algorithm (Pinocchio's ``aba``), on numpy or CasADi.

A port of ``pinocchio.aba`` for a free-flyer root and revolute joints (RX, RY, RZ), read
from a ``pinocchio.Model`` (joint placements, axes, inertias, gravity): the same algorithm on
the same numbers, so it agrees with ``pin.aba`` to round-off, and in CasADi SX it costs
about half the operations of ``M(q)^-1 (tau - b(q, v))`` with the mass matrix built from the
RNEA's Jacobian (:mod:`qm_pin.model.dynamics`).  The compiled closed loop of the simulator uses it.

Spatial vectors are pairs ``(linear, angular)`` of 3-vectors in each joint's frame
(Pinocchio's LOCAL convention); an articulated inertia is the 6x6 symmetric matrix
``[[A, B], [B^T, C]]`` kept as its three 3x3 blocks.  Units SI.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from . import _math as M
from ..infra.errors import ModelError

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
         "JointModelRZ": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class _Body:
    parent: int  #: index of the parent body in the list (-1: the world)
    R_pj: np.ndarray  #: rotation of the joint frame in the parent frame (placement)
    p_pj: np.ndarray  #: its origin in the parent frame, m
    axis: tuple[float, float, float] | None  #: revolute axis in the joint frame (None: root)
    #: rigid parts of the body, each ``(mass kg, CoM in the joint frame m, rotational
    #: inertia about that CoM kg m^2)``; numbers, or CasADi symbols (:func:`bodies_from_params`)
    parts: tuple


def _bodies(model: pin.Model) -> list[_Body]:
    out = []
    for j in range(1, model.njoints):
        name = model.joints[j].shortname()
        if j == 1:
            if name != "JointModelFreeFlyer":
                raise ModelError(f"aba: root joint must be a free flyer, not {name}")
            axis = None
        elif name in _AXES:
            axis = _AXES[name]
        else:
            raise ModelError(f"aba: joint {model.names[j]} of type {name} is not supported "
                             "(free-flyer root and RX/RY/RZ joints only)")
        placement, inertia = model.jointPlacements[j], model.inertias[j]
        out.append(_Body(model.parents[j] - 1, placement.rotation.copy(),
                         placement.translation.copy(), axis,
                         ((float(inertia.mass), inertia.lever.copy(), inertia.inertia.copy()),)))
    return out


def bodies_from_params(p, payload=0.0) -> list[_Body]:
    """The bodies of ``load_robot(p)``'s model straight from the parameters.

    ``p``: anything with the :class:`qm_pin.model.params.Params` attributes (floats, or CasADi
    symbols: then the ABA is a function of the parameters); ``payload``: a point mass (kg)
    at the end effector.  The same layout as the generated URDF (:mod:`qm_pin.model.urdf`,
    docs/conventions.md "The arm"): the base body with link 0 fixed to it, joint 1 (RX) at
    (0, 0, -L0), link 1 along -x to joint 2 (RY) at (-L1, 0, -L0), link 2 down to the end
    effector at (0, 0, -L2) of joint 2.  Rods: ``m L^2 / 12`` across, ``rod_axial_inertia``
    about their own axis.
    """
    eps = p.rod_axial_inertia
    I0, I1, I2 = p.m0 * p.L0 ** 2 / 12.0, p.m1 * p.L1 ** 2 / 12.0, p.m2 * p.L2 ** 2 / 12.0
    eye = np.eye(3)
    zero = M.diag3(0.0, 0.0, 0.0)
    base = ((p.m, M.vec(0.0, 0.0, 0.0), M.diag3(p.Ix, p.Iy, p.Iz)),
            (p.m0, M.vec(0.0, 0.0, -p.L0 / 2), M.diag3(I0, I0, eps)))
    link1 = ((p.m1, M.vec(-p.L1 / 2, 0.0, 0.0), M.diag3(eps, I1, I1)),)
    link2 = ((p.m2, M.vec(0.0, 0.0, -p.L2 / 2), M.diag3(I2, I2, eps)),
             (payload, M.vec(0.0, 0.0, -p.L2), zero))
    return [_Body(-1, eye, M.vec(0.0, 0.0, 0.0), None, base),
            _Body(0, eye, M.vec(0.0, 0.0, -p.L0), _AXES["JointModelRX"], link1),
            _Body(1, eye, M.vec(-p.L1, 0.0, 0.0), _AXES["JointModelRY"], link2)]


def _rot_axis(axis, angle):
    if axis == (1.0, 0.0, 0.0):
        return M.Rx(angle)
    if axis == (0.0, 1.0, 0.0):
        return M.Ry(angle)
    return M.Rz(angle)


def _motion_to_child(R, p, vl, w):
    """Motion (vl, w) at the parent origin, parent frame -> child origin, child frame."""
    Rt = M.T(R)
    return M.mv(Rt, vl - M.cross(p, w)), M.mv(Rt, w)


def _force_to_parent(R, p, f, n):
    """Force (f, n) at the child origin, child frame -> parent origin, parent frame."""
    f_p = M.mv(R, f)
    return f_p, M.mv(R, n) + M.cross(p, f_p)


def _inertia_to_parent(R, p, A, B, C):
    """X^* [[A, B], [B^T, C]] X^-1 for the child placement (R, p) in the parent."""
    Rt = M.T(R)
    A1, B1, C1 = M.mv(R, M.mv(A, Rt)), M.mv(R, M.mv(B, Rt)), M.mv(R, M.mv(C, Rt))
    P = M.skew(p)
    B2 = B1 - M.mv(A1, P)
    C2 = C1 - M.mv(M.T(B1), P) + M.mv(P, B1) - M.mv(P, M.mv(A1, P))
    return A1, B2, C2


def _outer(a, b):
    return M.mat([[a[i] * b[j] for j in range(3)] for i in range(3)])


def _spatial_inertia(body: _Body):
    """Blocks of a body's spatial inertia in its joint frame (the sum over its parts)."""
    out = None
    for m, c, I_com in body.parts:
        Pc = M.skew(c)
        blocks = (M.diag3(m, m, m), -m * Pc, I_com - m * M.mv(Pc, Pc))
        out = blocks if out is None else tuple(a + b for a, b in zip(out, blocks))
    return out


def aba(model_bodies: list[_Body], gravity, q, v, tau):
    """Joint accelerations ``a`` (nv) for (q, v, tau), Pinocchio's conventions.

    ``gravity``: the gravity vector in I (3 numbers or symbols; Pinocchio's model.gravity).
    """
    n = len(model_bodies)
    R_IB = M.quat_to_R(q[3], q[4], q[5], q[6])
    # pass 1: placements, velocities, bias accelerations and forces
    X, vel, c, IA, pA, S = [], [], [], [], [], []
    iq, iv = 7, 6
    for body in model_bodies:
        if body.axis is None:
            R, p = R_IB, M.concat(q[0], q[1], q[2])
            vl, w = M.concat(v[0], v[1], v[2]), M.concat(v[3], v[4], v[5])
            ci = None
        else:
            R = M.mv(body.R_pj, _rot_axis(body.axis, q[iq]))
            p = body.p_pj
            s = M.vec(*body.axis)
            vl_p, w_p = vel[body.parent]
            vl, w = _motion_to_child(R, p, vl_p, w_p)
            qd = v[iv]
            w = w + qd * s
            ci = (qd * M.cross(vl, s), qd * M.cross(w, s))
            iq, iv = iq + 1, iv + 1
        A, B, C = _spatial_inertia(body)
        h_l = M.mv(A, vl) + M.mv(B, w)
        h_a = M.mv(M.T(B), vl) + M.mv(C, w)
        X.append((R, p))
        vel.append((vl, w))
        c.append(ci)
        IA.append([A, B, C])
        pA.append([M.cross(w, h_l), M.cross(w, h_a) + M.cross(vl, h_l)])
        S.append(body.axis)
    # pass 2: articulated inertias, from the leaves to the root (D holds 1 / D_i)
    U, D, u = [None] * n, [None] * n, [None] * n
    for i in reversed(range(1, n)):
        A, B, C = IA[i]
        s = M.vec(*S[i])
        Ui = (M.mv(B, s), M.mv(C, s))
        Dinv = 1.0 / M.dot(s, Ui[1])  # 1 / D_i: multiplications below, not divisions
        ui = tau[5 + i] - M.dot(s, pA[i][1])
        U[i], D[i], u[i] = Ui, Dinv, ui
        V0, V1 = Ui[0] * Dinv, Ui[1] * Dinv
        Aa = A - _outer(V0, Ui[0])
        Ba = B - _outer(V0, Ui[1])
        Ca = C - _outer(V1, Ui[1])
        ci_l, ci_a = c[i]
        pa_l = pA[i][0] + M.mv(Aa, ci_l) + M.mv(Ba, ci_a) + V0 * ui
        pa_a = pA[i][1] + M.mv(M.T(Ba), ci_l) + M.mv(Ca, ci_a) + V1 * ui
        R, p = X[i]
        At, Bt, Ct = _inertia_to_parent(R, p, Aa, Ba, Ca)
        k = model_bodies[i].parent
        IA[k] = [IA[k][0] + At, IA[k][1] + Bt, IA[k][2] + Ct]
        f_p, n_p = _force_to_parent(R, p, pa_l, pa_a)
        pA[k] = [pA[k][0] + f_p, pA[k][1] + n_p]
    # root: a_gf = IA^-1 (tau - pA), then remove gravity: ddq = a_gf - X^-1 (-g)
    A, B, C = IA[0]
    I6 = _blocks6(A, B, C)
    rhs = M.concat(tau[0] - pA[0][0][0], tau[1] - pA[0][0][1], tau[2] - pA[0][0][2],
                   tau[3] - pA[0][1][0], tau[4] - pA[0][1][1], tau[5] - pA[0][1][2])
    a_root = M.spd_solve(I6, rhs)
    g_B = M.mv(M.T(R_IB), M.vec(*[-gravity[i] for i in range(3)]))
    acc = [(M.concat(a_root[0], a_root[1], a_root[2]), M.concat(a_root[3], a_root[4],
                                                                   a_root[5]))]
    ddq = [a_root[0] - g_B[0], a_root[1] - g_B[1], a_root[2] - g_B[2],
           a_root[3], a_root[4], a_root[5]]
    # pass 3: joint accelerations, from the root to the leaves
    for i in range(1, n):
        R, p = X[i]
        al_p, aw_p = acc[model_bodies[i].parent]
        al, aw = _motion_to_child(R, p, al_p, aw_p)
        al, aw = al + c[i][0], aw + c[i][1]
        qdd = (u[i] - M.dot(U[i][0], al) - M.dot(U[i][1], aw)) * D[i]  # D[i] holds 1/D_i
        s = M.vec(*S[i])
        acc.append((al, aw + qdd * s))
        ddq.append(qdd)
    return M.concat(*ddq)


def _blocks6(A, B, C):
    rows = [[A[i, j] for j in range(3)] + [B[i, j] for j in range(3)] for i in range(3)]
    rows += [[B[j, i] for j in range(3)] + [C[i, j] for j in range(3)] for i in range(3)]
    return M.mat(rows)


def aba_function(model: pin.Model) -> ca.Function:
    """CasADi SX Function ``(q, v, tau) -> a`` equal to ``pin.aba(model, ...)``."""
    bodies = _bodies(model)
    gravity = model.gravity.linear.copy()
    q, v, tau = ca.SX.sym("q", model.nq), ca.SX.sym("v", model.nv), ca.SX.sym("tau", model.nv)
    return ca.Function("aba", [q, v, tau], [aba(bodies, gravity, q, v, tau)],
                       ["q", "v", "tau"], ["a"])


def aba_numpy(model: pin.Model, q, v, tau) -> np.ndarray:
    """The same algorithm on numpy arrays (for tests)."""
    return np.asarray(aba(_bodies(model), model.gravity.linear.copy(), q, v, tau), dtype=float)
