"""The stage layer of every optimiser: dynamics, cost terms, constraints and their LQ data.

Modelled on Crocoddyl's action models and aligator's residual + constraint sets.  A problem
is N stages and a terminal stage (:class:`StageModel`), each

* a **dynamics model**: vehicle + actuation + integrator, ``x+ = F(x, u, p)``
  (:func:`step_function`: semi-implicit Euler or RK4, optional generalised disturbance d);
* **cost terms**: residual + weight, one class per kind (:class:`ControlRegularization`,
  :class:`Velocity`, :class:`Acceleration`, :class:`EePosition`, :class:`EeOrientation`,
  :class:`StateTracking`), and rows z >= 0 in the relaxed log barrier of :func:`barrier`:
  the stage cost ``sum ||w_i r_i||^2 + sum B(z_j)``;
* **constraints**: residual + set, the rows of ``c(x, u, p) <= 0`` (the negative orthant; a
  box is two such rows) and of ``e(x, u, p) = 0`` (equality), the fields of
  :class:`StageModel`; the path kinds of :data:`PATH_KINDS` (:func:`path_rows`).

:func:`lq_function` builds one stage's LQ data ``[A, B, f, Q, S, R, q_x, q_u, l]`` (+ the
constraint rows ``c, C_x, C_u, e, E_x, E_u``) in the tangent space of the state manifold,
with the gap through the difference of :mod:`ocp.lie`

    f = F(x, u) (-) x_{k+1},   A = d f / d dx,   B = d f / d du       (docs/solver.md, S5)

and a choice of Hessian: ``gauss_newton`` (2 J_r' J_r, plus B'' grad z grad z' of the
barrier) or ``lagrangian`` (the exact cost Hessian, the constraint curvature times the
multipliers lam, y and the dynamics curvature times the costates pi; weight ``wc`` between
the two: 0 is Gauss-Newton exactly).  ``gn``, ``csolver`` and the MPC build their stages
here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca

from . import lie
from .actuation import ThrusterActuation
from .vehicle import Vehicle

STEPS = ("euler", "rk4")
HESSIANS = ("gauss_newton", "lagrangian")


# ====================================================================== dynamics
def disturbance_size(vehicle: Vehicle) -> int:
    """Length of d: force in I (3), moment in B (3), one torque per joint."""
    return vehicle.nv


def generalized_disturbance(vehicle: Vehicle, q, d):
    """d = (f_I, m_B, tau_j) as a generalised force in Pinocchio's coordinates (nv)."""
    R_IB = lie.quat_to_R(q[3:lie.BASE_NQ])
    return ca.vertcat(ca.mtimes(R_IB.T, d[0:3]), d[3:vehicle.nv])


def _acceleration(vehicle: Vehicle, act: ThrusterActuation, q, v, u, d=None):
    """a = fd(q, v, S u (+ d as a generalised force))."""
    tau = ca.mtimes(ca.DM(act.matrix), u)
    if d is not None:
        tau = tau + generalized_disturbance(vehicle, q, d)
    return vehicle.fd(q, v, tau)


@lru_cache(maxsize=32)
def acceleration(vehicle: Vehicle, act: ThrusterActuation) -> ca.Function:
    """a(q, v, u) = fd(q, v, S u), m/s^2 and rad/s^2 (SX Function)."""
    if act.nv != vehicle.nv:
        from .actuation import ActuationError

        raise ActuationError(f"the actuation drives {act.n_joints} joints, the vehicle "
                             f"'{vehicle.name}' has {vehicle.n_joints}")
    q, v, u = ca.SX.sym("q", vehicle.nq), ca.SX.sym("v", vehicle.nv), ca.SX.sym("u", act.nu)
    return ca.Function("acc", [q, v, u], [_acceleration(vehicle, act, q, v, u)],
                       ["q", "v", "u"], ["a"])


def ode_rhs(vehicle: Vehicle, act: ThrusterActuation, x, u, d=None):
    """x' = (dq/dt on the ambient configuration, a) of the state x = (q, v)."""
    q, v = x[:vehicle.nq], x[vehicle.nq:]
    a = (acceleration(vehicle, act)(q, v, u) if d is None
         else _acceleration(vehicle, act, q, v, u, d))
    return ca.vertcat(vehicle.configuration_rate(q, v), a)


def _one_step(vehicle: Vehicle, act: ThrusterActuation, step: str, x, u, d, dt):
    """One step over dt.

    * ``euler``: semi-implicit, as Crocoddyl's IntegratedActionModelEuler:
      ``v+ = v + a dt``, ``q+ = q (+) v+ dt``;
    * ``rk4``: classical Runge-Kutta on the ambient ODE ``p_I' = R_IB v_B``,
      ``quat' = quat * (0, w_B) / 2``, ``th' = dth``, ``v' = a`` (quaternion renormalised).
    """
    nq = vehicle.nq
    if step == "euler":
        q, v = x[:nq], x[nq:]
        a = (acceleration(vehicle, act)(q, v, u) if d is None
             else _acceleration(vehicle, act, q, v, u, d))
        v_next = v + a * dt
        return ca.vertcat(vehicle.integrate(q, v_next * dt), v_next)
    k1 = ode_rhs(vehicle, act, x, u, d)
    k2 = ode_rhs(vehicle, act, x + dt / 2 * k1, u, d)
    k3 = ode_rhs(vehicle, act, x + dt / 2 * k2, u, d)
    k4 = ode_rhs(vehicle, act, x + dt * k3, u, d)
    x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.vertcat(lie.normalize(x_next[:nq]), x_next[nq:])


@lru_cache(maxsize=32)
def step_function(vehicle: Vehicle, act: ThrusterActuation, step: str = "euler",
                  disturbance: bool = False, substeps: int = 1) -> ca.Function:
    """The one discrete step of every optimiser (SX Function): ``substeps`` steps of
    dt / substeps of :func:`_one_step`.

    ``F(x, u, dt) -> x+``, or with ``disturbance`` ``F(x, u, d, dt) -> x+``: the constant
    generalised disturbance d = (f_I (3, in I), m_B (3, in B), tau_j (n_j)) added to the
    actuation, ``a = fd(q, v, S u + [R_IB^T f_I, m_B, tau_j])``.
    """
    if step not in STEPS:
        raise ValueError(f"unknown step '{step}' (choose {', '.join(STEPS)})")
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    acceleration(vehicle, act)          # checks that the actuation fits the vehicle
    x, u, dt = ca.SX.sym("x", vehicle.nx), ca.SX.sym("u", act.nu), ca.SX.sym("dt")
    d = ca.SX.sym("d", disturbance_size(vehicle)) if disturbance else None
    ins = [x, u, d, dt] if disturbance else [x, u, dt]
    names = ["x", "u", "d", "dt"] if disturbance else ["x", "u", "dt"]
    if substeps == 1:
        x_next = _one_step(vehicle, act, step, x, u, d, dt)
    else:
        one = ca.Function(f"F1_{step}", ins, [_one_step(vehicle, act, step, x, u, d, dt)])
        x_next = x
        for _ in range(substeps):
            x_next = one(*([x_next, u, d, dt / substeps] if disturbance
                           else [x_next, u, dt / substeps]))
    return ca.Function(f"F_{step}", ins, [x_next], names, ["x_next"])


# ====================================================================== cost terms
class Point:
    """The symbols of one knot (x, and u except at the terminal knot) with the frames and
    accelerations its terms share (computed once)."""

    def __init__(self, vehicle: Vehicle, actuation: ThrusterActuation, x, u=None) -> None:
        self.vehicle, self.actuation, self.x, self.u = vehicle, actuation, x, u
        self._pose = self._acc = None

    @property
    def q(self):
        return self.x[:self.vehicle.nq]

    @property
    def v(self):
        return self.x[self.vehicle.nq:]

    def ee_pose(self):
        """(R_I_ee, p_ee_I) of the knot."""
        if self._pose is None:
            self._pose = self.vehicle.ee_pose(self.q)
        return self._pose

    def acceleration(self):
        if self._acc is None:
            self._acc = acceleration(self.vehicle, self.actuation)(self.q, self.v, self.u)
        return self._acc


@dataclass(frozen=True)
class Term:
    """A least-squares cost term: ``||weight * residual(point)||^2`` (weight: the square
    root of the cost weight, a number or a parameter expression, scalar or per row)."""

    weight: object

    def residual(self, pt: Point):
        raise NotImplementedError

    def value(self, pt: Point):
        return self.weight * self.residual(pt)


@dataclass(frozen=True)
class ControlRegularization(Term):
    """u[rows] - u_ref (thrusts or joint torques about hover, or a control reference)."""

    reference: object = 0.0
    rows: object = None           #: a slice of u (None: every control)

    def residual(self, pt: Point):
        u = pt.u if self.rows is None else pt.u[self.rows]
        return u - self.reference


@dataclass(frozen=True)
class Velocity(Term):
    """v (generalised velocity, in the tangent space)."""

    def residual(self, pt: Point):
        return pt.v


@dataclass(frozen=True)
class Acceleration(Term):
    """a(x, u) = fd(q, v, S u)."""

    def residual(self, pt: Point):
        return pt.acceleration()


@dataclass(frozen=True)
class EePosition(Term):
    """p_ee_I(q) - p* (m)."""

    target: object = None

    def residual(self, pt: Point):
        return pt.ee_pose()[1] - self.target


@dataclass(frozen=True)
class EeOrientation(Term):
    """vec(R_I_ee(q) - R*) (row-major, 9)."""

    target: object = None        #: R* (3 x 3)

    def residual(self, pt: Point):
        return ca.vec((pt.ee_pose()[0] - self.target).T)


def state_error(vehicle: Vehicle, x, x_ref):
    """e(x, x_ref) (ndx): position (I), attitude vee(R_r^T R - R^T R_r)/2, joints, v."""
    nq = vehicle.nq
    R = lie.quat_to_R(x[3:7])
    R_r = lie.quat_to_R(x_ref[3:7])
    E = ca.mtimes(R_r.T, R) - ca.mtimes(R.T, R_r)
    e_R = 0.5 * ca.vertcat(E[2, 1], E[0, 2], E[1, 0])
    return ca.vertcat(x[0:3] - x_ref[0:3], e_R, x[7:nq] - x_ref[7:nq], x[nq:] - x_ref[nq:])


@dataclass(frozen=True)
class StateTracking(Term):
    """row_scale * e(x, x_ref) of :func:`state_error` (per-row weights and scales)."""

    reference: object = None
    row_scale: object = 1.0

    def residual(self, pt: Point):
        return self.row_scale * state_error(pt.vehicle, pt.x, self.reference)


def residual(terms, pt: Point):
    """The stacked weighted residual of a list of terms."""
    return ca.vertcat(*[t.value(pt) for t in terms])


def barrier(z, mu, delta):
    """(B, B', B'') of the relaxed log barrier at z (C^2, convex, finite for any z):

        B(z) = -mu ln z                                               z >= delta
        B(z) = mu (((z - 2 delta) / delta)^2 - 1) / 2 - mu ln delta    z < delta
    """
    inside = z >= delta
    zs = ca.fmax(z, delta)
    B = ca.if_else(inside, -mu * ca.log(zs),
                   mu * (((z - 2 * delta) / delta) ** 2 - 1) / 2 - mu * ca.log(delta))
    dB = ca.if_else(inside, -mu / zs, mu * (z - 2 * delta) / delta ** 2)
    ddB = ca.if_else(inside, mu / zs ** 2, mu / delta ** 2)
    return B, dB, ddB


# ====================================================================== constraints
#: The path constraint kinds on the state, their rows g(x) = row(x) - b >= 0:
#: tilt R_IB[2, 2] - cos(tilt_max), body height z - body_floor, end-effector height
#: z_ee - ee_floor.
PATH_KINDS = ("tilt_max", "body_floor", "ee_floor")


def path_bound(kind: str, value: float) -> float:
    """b of a path kind from its bound (tilt_max in rad -> cos; floors in m)."""
    return math.cos(value) if kind == "tilt_max" else float(value)


def path_row(vehicle: Vehicle, kind: str, x):
    """row(x) of a path kind (see :data:`PATH_KINDS`)."""
    if kind == "tilt_max":
        quat = x[3:lie.BASE_NQ]         # R_IB[2, 2] = 1 - 2 (qx^2 + qy^2)
        return 1 - 2 * (quat[0] ** 2 + quat[1] ** 2)
    if kind == "body_floor":
        return x[2]
    if kind == "ee_floor":
        return vehicle.ee_position(x[:vehicle.nq])[2]
    raise ValueError(f"unknown path kind '{kind}' (choose {', '.join(PATH_KINDS)})")


def path_rows(vehicle: Vehicle, kinds, x, b) -> list:
    """c_j = b_j - row_j(x) <= 0 of the path kinds with bound values b (numbers or symbols:
    the compiled code then serves every bound value)."""
    return [b[j] - path_row(vehicle, k, x) for j, k in enumerate(kinds)]


# ====================================================================== stage model
@dataclass(frozen=True)
class StageModel:
    """A multiple-shooting OCP given by CasADi Functions.

    Stage Functions take (x, u, p) and terminal ones (x, p_N); ``p`` holds stage parameters
    (time step, targets, ...) that change without recompiling.  A missing constraint or
    barrier Function means none of that kind.  Row names label the constraint rows in
    reports (e.g. 'thrust_max[2]').  ``barrier`` / ``terminal_barrier``: (x, u, p) / (x, pN)
    -> (z, mu, delta), rows z >= 0 in the relaxed log barrier of :func:`barrier`.
    """

    nx: int
    ndx: int
    nu: int
    dynamics: ca.Function            #: F(x, u, p) -> x_next
    integrate: ca.Function           #: (x, dx) -> x (+) dx
    difference: ca.Function          #: (x, y) -> y (-) x, the inverse of integrate
    running: ca.Function             #: (x, u, p) -> r
    terminal: ca.Function            #: (x, pN) -> r
    path_ineq: ca.Function | None = None      #: (x, u, p) -> c <= 0
    terminal_ineq: ca.Function | None = None  #: (x, pN) -> c <= 0
    path_eq: ca.Function | None = None        #: (x, u, p) -> e = 0
    terminal_eq: ca.Function | None = None    #: (x, pN) -> e = 0
    path_ineq_names: tuple[str, ...] = ()
    terminal_ineq_names: tuple[str, ...] = ()
    path_eq_names: tuple[str, ...] = ()
    terminal_eq_names: tuple[str, ...] = ()
    barrier: ca.Function | None = None           #: (x, u, p) -> z, mu, delta
    terminal_barrier: ca.Function | None = None  #: (x, pN) -> z, mu, delta

    def size_out(self, name: str) -> int:
        f = getattr(self, name)
        return 0 if f is None else int(f.size1_out(0))


def vehicle_model(vehicle: Vehicle, nu: int, dynamics: ca.Function, running: ca.Function,
                  terminal: ca.Function, **constraints) -> StageModel:
    """A :class:`StageModel` on ``vehicle``'s state manifold (its retraction and difference)."""
    x, y, dx = ca.SX.sym("x", vehicle.nx), ca.SX.sym("y", vehicle.nx), ca.SX.sym("dx",
                                                                                 vehicle.ndx)
    return StageModel(
        nx=vehicle.nx, ndx=vehicle.ndx, nu=nu, dynamics=dynamics,
        integrate=ca.Function("integrate", [x, dx], [vehicle.retract(x, dx)]),
        difference=ca.Function("difference", [x, y], [vehicle.state_difference(x, y)]),
        running=running, terminal=terminal, **constraints)


# ====================================================================== LQ data
def _at_zero(expr, z):
    return ca.substitute(expr, z, ca.DM.zeros(z.shape))


def _jac_at_zero(expr, d, z):
    return _at_zero(ca.jacobian(expr, d), z)


def _curvature(fn, args, lam, z, n1):
    """Blocks (xx, ux, uu) of the Hessian of lam' g at z = 0 (constraint curvature)."""
    if fn is None:
        return 0, 0, 0
    H = _at_zero(ca.hessian(ca.dot(lam, fn(*args)), z)[0], z)
    return H[:n1, :n1], H[n1:, :n1], H[n1:, n1:]


def _barrier_lq(fn, args, z):
    """(H, g, l) of the relaxed log barrier rows of ``fn`` (Gauss-Newton Hessian)."""
    rows, mu, delta = fn(*args)
    n = z.shape[0]
    H, g, l = ca.SX.zeros(n, n), ca.SX.zeros(n, 1), 0
    for i in range(rows.shape[0]):
        gz = _jac_at_zero(rows[i], z, z)
        B, dB, ddB = barrier(_at_zero(rows[i], z), mu, delta)
        H += ddB * ca.mtimes(gz.T, gz)
        g += dB * gz.T
        l += B
    return H, g, l


def lq_function(m: StageModel, n_p: int, hessian: str = "gauss_newton",
                dynamics_rows: slice = slice(None)) -> ca.Function:
    """One stage's LQ data: ``[A, B, f, Q, S, R, qx, qu, l ; c, C_x, C_u, e, E_x, E_u]``
    (column-major blocks, the layout of ``ocp/riccati.c``; constraint rows only if the model
    has them).

    ``gauss_newton``: ``(x, u, xn, p)``; ``lagrangian``: ``(x, u, xn, p, lam, y, pi, wc)``
    (module docstring), with the dynamics curvature of the gap rows ``dynamics_rows`` (all
    by default).
    """
    if hessian not in HESSIANS:
        raise ValueError(f"hessian must be one of {', '.join(HESSIANS)}, got {hessian!r}")
    nx, ndx, nu = m.nx, m.ndx, m.nu
    x, u, xn, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("xn", nx), ca.SX.sym("p", n_p)
    dx, du = ca.SX.sym("dx", ndx), ca.SX.sym("du", nu)
    z = ca.vertcat(dx, du)
    xp, up = m.integrate(x, dx), u + du
    gp = m.difference(xn, m.dynamics(xp, up, p))     # gap F (-) x_{k+1}, eq. S5
    A, B = _jac_at_zero(gp, dx, z), _jac_at_zero(gp, du, z)
    f = _at_zero(gp, z)
    rp = m.running(xp, up, p)
    r = _at_zero(rp, z)
    Jx, Ju = _jac_at_zero(rp, dx, z), _jac_at_zero(rp, du, z)
    Hxx, Hux, Huu = 2 * ca.mtimes(Jx.T, Jx), 2 * ca.mtimes(Ju.T, Jx), 2 * ca.mtimes(Ju.T, Ju)
    qx, qu, l = 2 * ca.mtimes(Jx.T, r), 2 * ca.mtimes(Ju.T, r), ca.sumsqr(r)
    ins = [x, u, xn, p]
    if hessian == "lagrangian":
        lam = ca.SX.sym("lam", m.size_out("path_ineq"))
        y = ca.SX.sym("y", m.size_out("path_eq"))
        pi, wc = ca.SX.sym("pi", ndx), ca.SX.sym("wc")
        ins += [lam, y, pi, wc]
        # wc = 1: exact Hessian of the cost (adds r' d2r), wc = 0: Gauss-Newton
        Hr = _at_zero(ca.hessian(ca.sumsqr(rp), z)[0], z)
        Hxx = Hxx + wc * (Hr[:ndx, :ndx] - Hxx)
        Hux = Hux + wc * (Hr[ndx:, :ndx] - Hux)
        Huu = Huu + wc * (Hr[ndx:, ndx:] - Huu)
        for fn, mult in ((m.path_ineq, lam), (m.path_eq, y)):
            cxx, cux, cuu = _curvature(fn, (xp, up, p), mult, z, ndx)
            Hxx, Hux, Huu = Hxx + cxx, Hux + cux, Huu + cuu
        Hd = _at_zero(ca.hessian(ca.dot(pi[dynamics_rows], gp[dynamics_rows]), z)[0], z)
        Hxx, Hux, Huu = Hxx + Hd[:ndx, :ndx], Hux + Hd[ndx:, :ndx], Huu + Hd[ndx:, ndx:]
    if m.barrier is not None:
        Hb, gb, lb = _barrier_lq(m.barrier, (xp, up, p), z)
        Hxx, Hux, Huu = Hxx + Hb[:ndx, :ndx], Hux + Hb[ndx:, :ndx], Huu + Hb[ndx:, ndx:]
        qx, qu, l = qx + gb[:ndx], qu + gb[ndx:], l + lb
    blk = [A, B, f, Hxx, Hux, Huu, qx, qu, l]
    cons = []
    for fn in (m.path_ineq, m.path_eq):
        if fn is None:
            continue
        gp = fn(xp, up, p)
        cons += [_at_zero(gp, z), _jac_at_zero(gp, dx, z), _jac_at_zero(gp, du, z)]
    out = ca.vertcat(*[ca.vec(o) for o in blk + cons])
    return ca.Function(f"lq_{hessian}", ins, [ca.densify(ca.cse(out))])


def terminal_lq_function(m: StageModel, n_pN: int, hessian: str = "gauss_newton") -> ca.Function:
    """The terminal stage's ``[P_N, p_N, l_N ; c_N, C_N, e_N, E_N]``.

    ``gauss_newton``: ``(x, pN)``; ``lagrangian``: ``(x, pN, lam, y, wc)``.
    """
    if hessian not in HESSIANS:
        raise ValueError(f"hessian must be one of {', '.join(HESSIANS)}, got {hessian!r}")
    nx, ndx = m.nx, m.ndx
    x, p, dx = ca.SX.sym("x", nx), ca.SX.sym("p", n_pN), ca.SX.sym("dx", ndx)
    xp = m.integrate(x, dx)
    rp = m.terminal(xp, p)
    r = _at_zero(rp, dx)
    J = _jac_at_zero(rp, dx, dx)
    H, g, l = 2 * ca.mtimes(J.T, J), 2 * ca.mtimes(J.T, r), ca.sumsqr(r)
    ins = [x, p]
    if hessian == "lagrangian":
        lam, wc = ca.SX.sym("lam", m.size_out("terminal_ineq")), ca.SX.sym("wc")
        y = ca.SX.sym("y", m.size_out("terminal_eq"))
        ins += [lam, y, wc]
        H = H + wc * (_at_zero(ca.hessian(ca.sumsqr(rp), dx)[0], dx) - H)
        for fn, mult in ((m.terminal_ineq, lam), (m.terminal_eq, y)):
            H = H + _curvature(fn, (xp, p), mult, dx, ndx)[0]
    if m.terminal_barrier is not None:
        Hb, gb, lb = _barrier_lq(m.terminal_barrier, (xp, p), dx)
        H, g, l = H + Hb, g + gb, l + lb
    parts = [H, g, l]
    for fn in (m.terminal_ineq, m.terminal_eq):
        if fn is None:
            continue
        gp = fn(xp, p)
        parts += [_at_zero(gp, dx), _jac_at_zero(gp, dx, dx)]
    out = ca.vertcat(*[ca.vec(o) for o in parts])
    return ca.Function(f"lq_terminal_{hessian}", ins, [ca.densify(ca.cse(out))])
