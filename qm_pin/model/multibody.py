"""Rigid-body algorithms of any free-flying Pinocchio model, on numpy or CasADi SX (one code).

:class:`Multibody` reads a ``pinocchio.Model`` (joint placements, axes, inertias, frames,
gravity) with a free-flyer root and one-dof joints -- revolute (``RX``, ``RY``, ``RZ``,
``RevoluteUnaligned``) or prismatic (``PX``, ``PY``, ``PZ``, ``PrismaticUnaligned``) -- and
runs, on numpy floats (a numeric model, for tests) or on CasADi SX scalars (the graphs of the
optimiser's Functions, :meth:`Multibody.functions`), Featherstone's algorithms (RBDA 2008):

* :meth:`~Multibody.frame_placement`: forward kinematics of any frame, ``(R_IF, p_F_I)``;
* :meth:`~Multibody.rnea`: inverse dynamics ``tau = M(q) a + b(q, v)`` incl. gravity, the
  recursive Newton-Euler algorithm (Table 5.1); :meth:`~Multibody.nle` ``= rnea(q, v, 0)``;
* :meth:`~Multibody.crba`: the joint-space inertia matrix by the composite-rigid-body
  algorithm (Table 6.2);
* :meth:`~Multibody.aba`: forward dynamics by the articulated-body algorithm (Table 7.1, with
  the floating base of section 9.4), and :meth:`~Multibody.fd_crba`, the same
  ``a = M^-1 (tau - b)`` by CRBA and a symbolic LDL^T solve.  The optimisers use the ABA:
  neither is faster to compile and to evaluate (on five joints the ABA's compiled stage
  data evaluate 4-14 % faster, gcc takes up to 11 % longer; on two, within the noise:
  ``benchmarks/bench_cold_start.py --fd``, benchmarks/README.md), and on the paper's
  ill-conditioned mass matrix it stays at round-off (4e-16) where CRBA + LDL^T loses four
  digits (3.5e-12; tests/test_multibody.py).

Conventions are Pinocchio's (docs/conventions.md): ``q = [p_B_I (3), quat_IB (x, y, z, w),
joints]``, ``v = [v_B, w_B, joint rates]`` (the base twist in B), a free flyer's
acceleration ``a[:6]`` the derivative of ``v[:6]``; each body's quantities are expressed in
its joint frame (LOCAL); spatial motions and forces are pairs ``(linear, angular)`` of
3-vectors; a body's spatial inertia is ``(m, h = m c, I_O)`` (mass, first moment, rotational
inertia about the joint frame's origin).  The viscous damping of ``model.damping`` is left
out, as Pinocchio's own algorithms leave it out.  Gravity is ``model.gravity``
(``(0, 0, -9.81)`` for a URDF parsed by Pinocchio), as a fictitious base acceleration
``a_0 = -a_g`` (Table 5.1).  Units SI.

Every vector is a tuple of scalars (numpy floats or SX): CasADi simplifies products with
the model's constant zeros and ones as it builds the graph, so an axis-aligned joint or an
identity placement costs no operation.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from . import _math as M
from ..infra.errors import ModelError

FREE_FLYER, REVOLUTE, PRISMATIC = "free-flyer", "revolute", "prismatic"

_UNIT = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
#: Pinocchio joint model -> (kind, axis or None when the model stores its own axis).
_JOINTS = {**{f"JointModelR{k}": (REVOLUTE, a) for k, a in _UNIT.items()},
           **{f"JointModelP{k}": (PRISMATIC, a) for k, a in _UNIT.items()},
           "JointModelRevoluteUnaligned": (REVOLUTE, None),
           "JointModelPrismaticUnaligned": (PRISMATIC, None)}


@dataclass(frozen=True)
class Body:
    """One body of the tree and the joint that carries it (numbers read from pin.Model)."""

    name: str       #: its joint's name in the model
    parent: int     #: index of the parent body (-1: the world)
    kind: str       #: FREE_FLYER, REVOLUTE or PRISMATIC
    axis: tuple     #: unit joint axis in the joint frame (() for the free flyer)
    iq: int         #: index of its first coordinate in q
    iv: int         #: index of its first coordinate in v
    R_pj: tuple     #: rotation of the joint frame (at q = 0) in the parent's frame, 3 rows
    p_pj: tuple     #: its origin in the parent's frame, m
    mass: float     #: kg
    h: tuple        #: first moment m c in the joint frame, kg m
    I_O: tuple      #: rotational inertia about the joint frame's origin, 3 rows, kg m^2


@dataclass(frozen=True)
class Frame:
    """An operational frame fixed to a body: its placement in the body's joint frame."""

    body: int       #: -1: the world
    R: tuple
    p: tuple


# ---------------------------------------------------------------------- 3-vector algebra
# Vectors are 3-tuples, matrices tuples of 3 rows; scalars numpy floats or CasADi SX.
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _mv(R, x):
    """R x."""
    return (_dot(R[0], x), _dot(R[1], x), _dot(R[2], x))


def _mtv(R, x):
    """R^T x."""
    return tuple(R[0][j] * x[0] + R[1][j] * x[1] + R[2][j] * x[2] for j in range(3))


def _mm(A, B):
    """A B."""
    cols = tuple(zip(*B))
    return tuple(tuple(_dot(A[i], cols[j]) for j in range(3)) for i in range(3))


def _mmt(A, B):
    """A B^T."""
    return tuple(tuple(_dot(A[i], B[j]) for j in range(3)) for i in range(3))


def _sym_rot(R, S):
    """R S R^T of a symmetric S (the upper triangle computed, mirrored)."""
    RS = _mm(R, S)
    out = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            out[i][j] = out[j][i] = _dot(RS[i], R[j])
    return tuple(map(tuple, out))


def _skew(p):
    return ((0.0, -p[2], p[1]), (p[2], 0.0, -p[0]), (-p[1], p[0], 0.0))


_ZERO = (0.0, 0.0, 0.0)
_EYE = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _numbers(a) -> tuple:
    return tuple(tuple(float(x) for x in row) for row in np.asarray(a, dtype=float))


# ---------------------------------------------------------------------- spatial algebra
# Motions m = (v, w), forces f = (f, n) at a frame's origin, in that frame.
def _motion_inv(X, m):
    """A motion of the parent frame in the child's: X^-1 m for the child placement X = (R, p)
    in the parent (Pinocchio's ``SE3.actInv``)."""
    R, p = X
    return _mtv(R, _sub(m[0], _cross(p, m[1]))), _mtv(R, m[1])


def _force_act(X, f):
    """A force of the child frame in the parent's (``SE3.act`` on forces)."""
    R, p = X
    f_p = _mv(R, f[0])
    return f_p, _add(_mv(R, f[1]), _cross(p, f_p))


def _motion_cross(m1, m2):
    """m1 x m2 (RBDA eq. 2.31, linear-angular order)."""
    return (_add(_cross(m1[1], m2[0]), _cross(m1[0], m2[1])), _cross(m1[1], m2[1]))


def _force_cross(m, f):
    """m x* f (RBDA eq. 2.32)."""
    return _cross(m[1], f[0]), _add(_cross(m[1], f[1]), _cross(m[0], f[0]))


def _inertia_mul(m, h, I_O, vel):
    """Spatial inertia (m, h, I_O) times a motion: (m v - h x w, I_O w + h x v)."""
    v, w = vel
    return _sub(_scale(m, v), _cross(h, w)), _add(_mv(I_O, w), _cross(h, v))


def _subspace(body: Body, x):
    """S x: the joint's motion for the rate (or acceleration) x."""
    if body.kind == REVOLUTE:
        return _ZERO, _scale(x, body.axis)
    return _scale(x, body.axis), _ZERO


def _subspace_t(body: Body, f):
    """S^T f: the joint's component of a force (or of an articulated inertia's column)."""
    return _dot(body.axis, f[1] if body.kind == REVOLUTE else f[0])


# ---------------------------------------------------------------------- the model
class Multibody:
    """A free-flying tree of rigid bodies read from a ``pinocchio.Model`` (module docstring).

    Raises :class:`~qm_pin.infra.errors.ModelError` naming the joint that is not supported.
    """

    def __init__(self, model) -> None:
        self.nq, self.nv = int(model.nq), int(model.nv)
        self.gravity = (tuple(float(x) for x in model.gravity.linear),
                        tuple(float(x) for x in model.gravity.angular))
        self.bodies = tuple(_body(model, j) for j in range(1, model.njoints))
        self.frames = {f.name: Frame(int(f.parentJoint) - 1, _numbers(f.placement.rotation),
                                     tuple(float(x) for x in f.placement.translation))
                       for f in model.frames}

    @cached_property
    def n_joints(self) -> int:
        return self.nv - 6

    # ------------------------------------------------------------------ kinematics
    def _placement(self, b: Body, q):
        """(R, p) of body ``b``'s joint frame in its parent's frame at ``q`` (liMi)."""
        if b.kind == FREE_FLYER:
            R_j, p_j = _quat_to_R(*q[b.iq + 3:b.iq + 7]), tuple(q[b.iq:b.iq + 3])
            return _mm(b.R_pj, R_j), _add(b.p_pj, _mv(b.R_pj, p_j))
        if b.kind == REVOLUTE:
            return _mm(b.R_pj, _axis_rotation(b.axis, q[b.iq])), b.p_pj
        return b.R_pj, _add(b.p_pj, _mv(b.R_pj, _scale(q[b.iq], b.axis)))

    def _placements(self, q) -> list[tuple]:
        return [self._placement(b, q) for b in self.bodies]

    def frame_placement(self, q, name: str):
        """(R_IF (3 x 3), p_F_I (3)) of frame ``name`` in the world at ``q`` (oMf)."""
        frame = self._frame(name)
        q = _inputs(q, self.nq)
        R_I, p_I = frame.R, frame.p
        b = frame.body
        while b >= 0:                   # oMf = oMi liMi ... jMf, from the frame to the root
            R, p = self._placement(self.bodies[b], q)
            R_I, p_I = _mm(R, R_I), _add(p, _mv(R, p_I))
            b = self.bodies[b].parent
        return _out_matrix(R_I), _out_vector(p_I)

    def _frame(self, name: str) -> Frame:
        if name not in self.frames:
            raise ModelError(f"the model has no frame named '{name}'")
        return self.frames[name]

    # ------------------------------------------------------------------ dynamics
    def _base_acceleration(self, X):
        """-a_g, the fictitious acceleration of the world, in the root body's frame."""
        g_l, g_a = self.gravity
        return _motion_inv(X, (_scale(-1.0, g_l), _scale(-1.0, g_a)))

    def rnea(self, q, v, a, gravity: bool = True):
        """tau = M(q) a + b(q, v) (nv): RBDA Table 5.1, a_0 = -a_g (without: ``gravity``)."""
        q, v, a = _inputs(q, self.nq), _inputs(v, self.nv), _inputs(a, self.nv)
        return _out_vector(self._rnea(q, v, a, gravity))

    def _rnea(self, q, v, a, gravity: bool = True) -> list:
        X = self._placements(q)
        vel, acc, force = [], [], []
        for i, b in enumerate(self.bodies):
            if b.kind == FREE_FLYER:         # S = 1: v_1 = v_J, c_1 = v_1 x v_J = 0
                vi = (tuple(v[b.iv:b.iv + 3]), tuple(v[b.iv + 3:b.iv + 6]))
                aJ = (tuple(a[b.iv:b.iv + 3]), tuple(a[b.iv + 3:b.iv + 6]))
                a0 = self._base_acceleration(X[i]) if gravity else (_ZERO, _ZERO)
                ai = (_add(a0[0], aJ[0]), _add(a0[1], aJ[1]))
            else:
                vJ = _subspace(b, v[b.iv])
                vp = _motion_inv(X[i], vel[b.parent])
                vi = (_add(vp[0], vJ[0]), _add(vp[1], vJ[1]))
                ap = _motion_inv(X[i], acc[b.parent])
                aS = _subspace(b, a[b.iv])
                c = _motion_cross(vi, vJ)
                ai = (_add(_add(ap[0], aS[0]), c[0]), _add(_add(ap[1], aS[1]), c[1]))
            Iv = _inertia_mul(b.mass, b.h, b.I_O, vi)
            Ia = _inertia_mul(b.mass, b.h, b.I_O, ai)
            vxIv = _force_cross(vi, Iv)
            vel.append(vi)
            acc.append(ai)
            force.append([_add(Ia[0], vxIv[0]), _add(Ia[1], vxIv[1])])
        tau = [None] * self.nv
        for i in reversed(range(len(self.bodies))):
            b, f = self.bodies[i], force[i]
            if b.kind == FREE_FLYER:
                tau[b.iv:b.iv + 6] = [*f[0], *f[1]]
            else:
                tau[b.iv] = _subspace_t(b, f)
            if b.parent >= 0:
                fp = _force_act(X[i], f)
                force[b.parent] = [_add(force[b.parent][0], fp[0]),
                                   _add(force[b.parent][1], fp[1])]
        return tau

    def nle(self, q, v):
        """b(q, v) = rnea(q, v, 0): Coriolis, centrifugal and gravity terms (nv)."""
        return self.rnea(q, v, (0.0,) * self.nv)

    def gravity_torques(self, q):
        """g(q) = rnea(q, 0, 0) (nv)."""
        return self.rnea(q, (0.0,) * self.nv, (0.0,) * self.nv)

    def crba(self, q):
        """M(q) (nv x nv, symmetric): the composite-rigid-body algorithm, RBDA Table 6.2.

        Composite inertias are kept as (m, h, I_O); carried to the parent's frame by
        ``h' = R h + m p``, ``I_O' = R I_O R^T - [p]x[R h]x - [R h]x[p]x - m [p]x^2``.
        """
        return _out_matrix(self._crba(_inputs(q, self.nq)))

    def _crba(self, q) -> list[list]:
        X = self._placements(q)
        comp = [[b.mass, b.h, b.I_O] for b in self.bodies]
        H = [[0.0] * self.nv for _ in range(self.nv)]
        for i in reversed(range(len(self.bodies))):
            b = self.bodies[i]
            m, h, I_O = comp[i]
            if b.kind == FREE_FLYER:
                k = b.iv
                rows = _inertia_rows(m, h, I_O)
                for r in range(6):
                    for c in range(6):
                        H[k + r][k + c] = rows[r][c]
            else:
                F = _inertia_mul(m, h, I_O, _subspace(b, 1.0))
                H[b.iv][b.iv] = _subspace_t(b, F)
                j = i
                while self.bodies[j].parent >= 0:
                    F = _force_act(X[j], F)
                    j = self.bodies[j].parent
                    bj = self.bodies[j]
                    col = ([*F[0], *F[1]] if bj.kind == FREE_FLYER else [_subspace_t(bj, F)])
                    for r, value in enumerate(col):
                        H[bj.iv + r][b.iv] = H[b.iv][bj.iv + r] = value
            if b.parent >= 0:
                mp, hp, Ip = _inertia_to_parent(X[i], m, h, I_O)
                pc = comp[b.parent]
                comp[b.parent] = [pc[0] + mp, _add(pc[1], hp),
                                  tuple(_add(r1, r2) for r1, r2 in zip(pc[2], Ip))]
        return H

    def aba(self, q, v, tau):
        """Forward dynamics a (nv) of (q, v, tau): the articulated-body algorithm, RBDA
        Table 7.1; the free-flyer root as the floating base of RBDA section 9.4
        (``a_1 = IA_1^-1 (tau_1 - pA_1)``, with gravity as ``a_0 = -a_g``).

        Articulated inertias are kept as blocks ``[[A, B], [B^T, C]]`` (A, C symmetric).
        """
        q, v, tau = _inputs(q, self.nq), _inputs(v, self.nv), _inputs(tau, self.nv)
        X = self._placements(q)
        n = len(self.bodies)
        vel, c, IA, pA = [], [], [], []
        # pass 1 (root to leaves): velocities, bias accelerations c_i, IA_i = I_i, pA_i
        for i, b in enumerate(self.bodies):
            if b.kind == FREE_FLYER:
                vi = (tuple(v[b.iv:b.iv + 3]), tuple(v[b.iv + 3:b.iv + 6]))
                ci = None
            else:
                vJ = _subspace(b, v[b.iv])
                vp = _motion_inv(X[i], vel[b.parent])
                vi = (_add(vp[0], vJ[0]), _add(vp[1], vJ[1]))
                ci = _motion_cross(vi, vJ)
            vel.append(vi)
            c.append(ci)
            IA.append(_blocks(b.mass, b.h, b.I_O))
            pA.append(list(_force_cross(vi, _inertia_mul(b.mass, b.h, b.I_O, vi))))
        # pass 2 (leaves to root): U_i, D_i, u_i; articulated inertias and bias forces
        U, Dinv, u = [None] * n, [None] * n, [None] * n
        for i in reversed(range(n)):
            b = self.bodies[i]
            if b.kind == FREE_FLYER:
                continue
            A, B, C = IA[i]
            Ui = _blocks_mul(A, B, C, _subspace(b, 1.0))
            Di = 1.0 / _subspace_t(b, Ui)           # one division, multiplications below
            ui = tau[b.iv] - _subspace_t(b, pA[i])
            U[i], Dinv[i], u[i] = Ui, Di, ui
            W = (_scale(Di, Ui[0]), _scale(Di, Ui[1]))          # U_i / D_i
            Aa = _sym_minus_outer(A, W[0], Ui[0])
            Ba = tuple(tuple(B[r][k] - W[0][r] * Ui[1][k] for k in range(3)) for r in range(3))
            Ca = _sym_minus_outer(C, W[1], Ui[1])
            Ic = _blocks_mul(Aa, Ba, Ca, c[i])
            pa = (_add(_add(pA[i][0], Ic[0]), _scale(ui, W[0])),
                  _add(_add(pA[i][1], Ic[1]), _scale(ui, W[1])))
            At, Bt, Ct = _blocks_to_parent(X[i], Aa, Ba, Ca)
            Ap, Bp, Cp = IA[b.parent]
            IA[b.parent] = (_madd(Ap, At), _madd(Bp, Bt), _madd(Cp, Ct))
            fp = _force_act(X[i], pa)
            pA[b.parent] = [_add(pA[b.parent][0], fp[0]), _add(pA[b.parent][1], fp[1])]
        # pass 3 (root to leaves): accelerations
        ddq = [None] * self.nv
        acc: list = [None] * n
        for i, b in enumerate(self.bodies):
            if b.kind == FREE_FLYER:
                rhs = [tau[b.iv + k] - x for k, x in enumerate((*pA[i][0], *pA[i][1]))]
                a1 = _spd_solve(_blocks_rows(*IA[i]), rhs)
                acc[i] = (tuple(a1[0:3]), tuple(a1[3:6]))          # includes a_0 = -a_g
                g = self._base_acceleration(X[i])
                ddq[b.iv:b.iv + 6] = [x - y for x, y in zip(a1, (*g[0], *g[1]))]
            else:
                ap = _motion_inv(X[i], acc[b.parent])
                ai = (_add(ap[0], c[i][0]), _add(ap[1], c[i][1]))
                qdd = (u[i] - _dot(U[i][0], ai[0]) - _dot(U[i][1], ai[1])) * Dinv[i]
                aS = _subspace(b, qdd)
                acc[i] = (_add(ai[0], aS[0]), _add(ai[1], aS[1]))
                ddq[b.iv] = qdd
        return _out_vector(ddq)

    def fd_crba(self, q, v, tau):
        """a = M(q)^-1 (tau - b(q, v)) by :meth:`crba`, :meth:`nle` and an LDL^T solve."""
        q, v, tau = _inputs(q, self.nq), _inputs(v, self.nv), _inputs(tau, self.nv)
        b = self._rnea(q, v, (0.0,) * self.nv)
        return _out_vector(_spd_solve(self._crba(q), [tau[k] - b[k] for k in range(self.nv)]))

    # ------------------------------------------------------------------ CasADi Functions
    def functions(self, frames=(), forward: str = "aba") -> dict[str, ca.Function]:
        """SX Functions ``fd(q, v, tau) -> a`` (``forward``: 'aba' or 'crba'),
        ``rnea(q, v, a) -> tau``, ``nle(q, v) -> b``, ``crba(q) -> M`` and, for each name in
        ``frames``, ``frame_<name>(q) -> (R_IF, p_F_I)``."""
        if forward not in ("aba", "crba"):
            raise ValueError(f"forward must be 'aba' or 'crba', not {forward!r}")
        q, v = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv)
        a, tau = ca.SX.sym("a", self.nv), ca.SX.sym("tau", self.nv)
        fd = self.aba if forward == "aba" else self.fd_crba
        out = {"fd": ca.Function("fd", [q, v, tau], [fd(q, v, tau)], ["q", "v", "tau"],
                                 ["a"]),
               "rnea": ca.Function("rnea", [q, v, a], [self.rnea(q, v, a)],
                                   ["q", "v", "a"], ["tau"]),
               "nle": ca.Function("nle", [q, v], [self.nle(q, v)], ["q", "v"], ["b"]),
               "crba": ca.Function("crba", [q], [self.crba(q)], ["q"], ["M"])}
        for name in frames:
            R, p = self.frame_placement(q, name)
            out[f"frame_{name}"] = ca.Function("frame", [q], [R, p], ["q"], ["R_IF", "p_F_I"])
        return out


# ---------------------------------------------------------------------- reading the model
def _body(model, j: int) -> Body:
    joint = model.joints[j]
    kind_name = joint.shortname()
    name = model.names[j]
    if j == 1:
        if kind_name != "JointModelFreeFlyer":
            raise ModelError(f"joint '{name}': the root must be a free flyer, not {kind_name}")
        kind, axis = FREE_FLYER, ()
    elif kind_name in _JOINTS:
        kind, axis = _JOINTS[kind_name]
        if axis is None:
            axis = tuple(float(x) for x in joint.extract().axis)
    else:
        raise ModelError(f"joint '{name}' of type {kind_name} is not supported (one-dof "
                         f"revolute or prismatic joints on a free-flyer root)")
    if model.parents[j] == 0 and j != 1:
        raise ModelError(f"joint '{name}' hangs from the world: only the free flyer may")
    inertia, X = model.inertias[j], model.jointPlacements[j]
    m, c = float(inertia.mass), np.asarray(inertia.lever, dtype=float)
    I_O = np.asarray(inertia.inertia, dtype=float) + m * (c @ c * np.eye(3) - np.outer(c, c))
    return Body(name, int(model.parents[j]) - 1, kind, axis, int(joint.idx_q),
                int(joint.idx_v), _numbers(X.rotation),
                tuple(float(x) for x in X.translation), m, tuple(float(x) for x in m * c),
                _numbers(I_O))


# ---------------------------------------------------------------------- helpers
def _inputs(x, n: int) -> tuple:
    """The n scalars of a numpy / sequence or CasADi SX vector (MX: call the SX Functions)."""
    if isinstance(x, ca.MX):
        raise TypeError("Multibody runs on numpy or SX scalars: call its functions() on MX")
    if isinstance(x, ca.SX):
        if x.numel() != n:
            raise ValueError(f"expected {n} entries, got a {x.shape[0]}x{x.shape[1]} SX")
        return tuple(x[i] for i in range(n))
    if isinstance(x, tuple) and len(x) == n:
        return x
    arr = np.asarray(x, dtype=float).ravel()
    if arr.size != n:
        raise ValueError(f"expected {n} entries, got {arr.size}")
    return tuple(arr)


def _is_symbolic(xs) -> bool:
    return any(isinstance(x, (ca.SX, ca.MX)) for x in xs)


def _out_vector(xs):
    xs = list(xs)
    if _is_symbolic(xs):
        return ca.vertcat(*xs)
    return np.array([float(x) for x in xs])


def _out_matrix(rows):
    flat = [x for r in rows for x in r]
    if _is_symbolic(flat):
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array([[float(x) for x in r] for r in rows])


def _quat_to_R(x, y, z, w):
    """Rotation of a unit quaternion (x, y, z, w): :func:`qm_pin.model._math.quat_to_R`
    (Eigen's)."""
    R = M.quat_to_R(x, y, z, w)
    return tuple(tuple(R[i, j] for j in range(3)) for i in range(3))


def _axis_rotation(axis, angle):
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues; a +-X/Y/Z axis directly)."""
    c, s = M.cos(angle), M.sin(angle)
    for k in range(3):
        if abs(axis[k]) == 1.0:             # aligned (unit axis: the others are zero)
            s = s if axis[k] > 0 else -s
            i, j = (k + 1) % 3, (k + 2) % 3
            R = [[0.0] * 3 for _ in range(3)]
            R[k][k] = 1.0
            R[i][i], R[i][j], R[j][i], R[j][j] = c, -s, s, c
            return tuple(map(tuple, R))
    a, omc = axis, 1.0 - c
    K = _skew(a)
    return tuple(tuple((c if i == j else 0.0) + s * K[i][j] + omc * (a[i] * a[j])
                       for j in range(3)) for i in range(3))


def _inertia_rows(m, h, I_O):
    """The 6 x 6 spatial inertia [[m 1, -[h]x], [[h]x, I_O]] as rows."""
    H = _skew(h)
    rows = [[m if r == k else 0.0 for k in range(3)] + [-H[r][k] for k in range(3)]
            for r in range(3)]
    rows += [[H[r][k] for k in range(3)] + list(I_O[r]) for r in range(3)]
    return rows


def _inertia_to_parent(X, m, h, I_O):
    """(m, h, I_O) of a child frame in the parent's (RBDA eq. 2.66 for the parameters)."""
    R, p = X
    Rh = _mv(R, h)
    I_r = _sym_rot(R, I_O)
    ph = _dot(p, Rh)
    pp = _dot(p, p)
    # -[p]x[Rh]x - [Rh]x[p]x = 2 (p.Rh) 1 - p Rh^T - Rh p^T; -[p]x^2 = |p|^2 1 - p p^T
    out = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            d = (2.0 * ph + m * pp) if i == j else 0.0
            out[i][j] = out[j][i] = (I_r[i][j] + d - p[i] * Rh[j] - Rh[i] * p[j]
                                     - m * p[i] * p[j])
    return m, _add(Rh, _scale(m, p)), tuple(map(tuple, out))


def _blocks(m, h, I_O):
    """[[A, B], [B^T, C]] of a rigid body's spatial inertia: A = m 1, B = -[h]x, C = I_O."""
    H = _skew(h)
    A = tuple(tuple(m if r == k else 0.0 for k in range(3)) for r in range(3))
    return A, tuple(tuple(-x for x in row) for row in H), I_O


def _blocks_mul(A, B, C, mot):
    """[[A, B], [B^T, C]] (v, w) = (A v + B w, B^T v + C w)."""
    v, w = mot
    return _add(_mv(A, v), _mv(B, w)), _add(_mtv(B, v), _mv(C, w))


def _sym_minus_outer(S, a, b):
    """S - a b^T for a symmetric result (a b^T symmetric: a = b / D)."""
    out = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            out[i][j] = out[j][i] = S[i][j] - a[i] * b[j]
    return tuple(map(tuple, out))


def _madd(A, B):
    return tuple(_add(ra, rb) for ra, rb in zip(A, B))


def _blocks_to_parent(X, A, B, C):
    """X^* [[A, B], [B^T, C]] X^-1 for the child placement X = (R, p) in the parent:
    ``A' = R A R^T``, ``B' = R B R^T - A' [p]x``,
    ``C' = R C R^T - (R B R^T)^T [p]x + [p]x (R B R^T) - [p]x A' [p]x`` (RBDA eq. 2.66)."""
    R, p = X
    A1, C1 = _sym_rot(R, A), _sym_rot(R, C)
    B1 = _mmt(_mm(R, B), R)
    P = _skew(p)
    A1P = _mm(A1, P)
    B2 = tuple(tuple(B1[i][j] - A1P[i][j] for j in range(3)) for i in range(3))
    B1tP = _mm(tuple(zip(*B1)), P)
    PB1 = _mm(P, B1)
    PA1P = _mm(P, A1P)
    out = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            out[i][j] = out[j][i] = C1[i][j] - B1tP[i][j] + PB1[i][j] - PA1P[i][j]
    return A1, B2, tuple(map(tuple, out))


def _blocks_rows(A, B, C):
    rows = [list(A[r]) + list(B[r]) for r in range(3)]
    rows += [[B[k][r] for k in range(3)] + list(C[r]) for r in range(3)]
    return rows


def _spd_solve(A, b):
    """x = A^-1 b for a symmetric positive-definite A (lists of rows): LDL^T without
    pivoting, one division per pivot, unrolled on any scalars."""
    n = len(b)
    L = [[0.0] * n for _ in range(n)]
    D, Dinv = [0.0] * n, [0.0] * n
    for j in range(n):
        LD = [L[j][k] * D[k] for k in range(j)]
        D[j] = A[j][j] - sum((LD[k] * L[j][k] for k in range(j)), 0.0)
        Dinv[j] = 1.0 / D[j]
        for i in range(j + 1, n):
            L[i][j] = (A[i][j] - sum((L[i][k] * LD[k] for k in range(j)), 0.0)) * Dinv[j]
    y = [0.0] * n
    for i in range(n):
        y[i] = b[i] - sum((L[i][k] * y[k] for k in range(i)), 0.0)
    x = [0.0] * n
    for i in reversed(range(n)):
        x[i] = y[i] * Dinv[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), 0.0)
    return x
