"""The prediction model and the Gauss-Newton LQ data of the receding-horizon controller.

One MPC problem over N knots of dt (docs/mpc.md): states x_k = (q, v) of ``pb.vehicle``,
controls u_k (thrusts, joint torques) of ``pb.actuation``,

    min  sum_k l(x_k, u_k, r_k) + l_N(x_N, r_N)
    s.t. x_{k+1} = F(x_k, u_k, d),  x_0 = x measured,

with the tracking cost as least-squares residuals (Gauss-Newton Hessian 2 J_r^T J_r)

    l   = |W_x^1/2 e(x, x_ref)|^2 + |W_u^1/2 (u - u_ref)|^2 + w_ee |p_ee(q) - p_ee_ref|^2
          + sum_i B(g_i(x, u) / s_i),

e(x, x_ref) = (p_I - p_ref, vee(R_ref^T R - R^T R_ref) / 2, th - th_ref, v - v_ref) (16), and
every inequality g_i >= 0 (thrust and torque box, tilt, body and end-effector floors, the
formulas of :func:`ocp.transcription.path_constraints`) in a relaxed logarithmic barrier

    B(z) = -mu ln z                                  z >= delta
    B(z) = mu (((z - 2 delta) / delta)^2 - 1) / 2 - mu ln delta      z < delta

(C^2, convex, finite for any z: a prediction that starts infeasible, after a disturbance,
still has a well-defined cost whose gradient pushes it back).  Its Gauss-Newton Hessian is
B''(z) grad z grad z^T (positive semi-definite), its gradient B'(z) grad z.

F is the vehicle's step (semi-implicit Euler or RK4, as :mod:`ocp.model`) with a constant
generalised-force disturbance d = (f_I (3, in I), m_B (3, in B), tau_j (n_j)) added to the
actuation: ``a = fd(q, v, S u + [R_IB^T f_I, m_B, tau_j])``.  d is the estimate of
:mod:`ocp.mpc.estimator` (offset-free tracking).

Parameters (no recompilation when they change): per knot r_k = (x_ref, u_ref, p_ee_ref);
global G = (dt, d, W_x, W_u, w_ee, terminal W_x, terminal w_ee, bounds, mu, delta).  The
compiled code depends on the vehicle, the step, N and which inequality kinds are on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from qm_pin.sim.layout import Layout

from .. import lie
from ..actuation import ThrusterActuation
from ..problem import Problem
from ..riccati import stage_length
from ..transcription import path_constraints
from ..vehicle import Vehicle

#: Inequality kinds of the MPC (state rows in the formulas of path_constraints).
PATH_KINDS = ("tilt_max", "body_floor", "ee_floor")
#: Row scales s_i of the barrier (units of g_i): N for thrust, N m for torque, cos(tilt)
#: for tilt, m for the floors.
SCALE = {"thrust": 1.0, "torque": 0.5, "tilt_max": 0.1, "body_floor": 0.05,
         "ee_floor": 0.01}


def disturbance_size(vehicle: Vehicle) -> int:
    """Length of d: force in I (3), moment in B (3), one torque per joint."""
    return vehicle.nv


def ref_layout(vehicle: Vehicle, act: ThrusterActuation) -> Layout:
    """Per-knot reference r_k = (x_ref, u_ref, p_ee_ref, s_k, f_k): s_k scales the weights
    of the configuration and control errors (1 along a motion; small after its end, where
    only the end effector and rest are asked for), f_k those of the end effector (1 along
    a motion, ee_hold / ee while holding a point)."""
    return Layout("mpc_ref", (("x", vehicle.nx), ("u", act.nu), ("ee", 3), ("scale", 1),
                              ("ee_factor", 1)))


def global_layout(vehicle: Vehicle, act: ThrusterActuation, kinds: tuple[str, ...]) -> Layout:
    """G = (dt, d, weights, bounds, barrier) of the whole horizon."""
    ndx = vehicle.ndx
    return Layout("mpc_global", (
        ("dt", 1), ("d", disturbance_size(vehicle)), ("w_x", ndx), ("w_u", act.nu),
        ("w_ee", 1), ("w_x_N", ndx), ("w_ee_N", 1), ("u_min", act.nu), ("u_max", act.nu),
        ("beta", len(kinds)), ("mu", 1), ("delta", 1)))


def generalized_disturbance(vehicle: Vehicle, q, d):
    """d = (f_I, m_B, tau_j) as a generalised force in Pinocchio's coordinates (nv)."""
    R_IB = lie.quat_to_R(q[3:lie.BASE_NQ])
    return ca.vertcat(ca.mtimes(R_IB.T, d[0:3]), d[3:vehicle.nv])


def _acceleration(vehicle: Vehicle, act: ThrusterActuation, q, v, u, d):
    tau = ca.mtimes(ca.DM(act.matrix), u) + generalized_disturbance(vehicle, q, d)
    return vehicle.fd(q, v, tau)


def step_function(vehicle: Vehicle, act: ThrusterActuation, step: str,
                  substeps: int = 1) -> ca.Function:
    """F(x, u, d, dt) -> x+: ``substeps`` steps of dt / substeps of the schemes of
    :mod:`ocp.model`, with the disturbance d."""
    nq = vehicle.nq
    x, u = ca.SX.sym("x", vehicle.nx), ca.SX.sym("u", act.nu)
    d, dt = ca.SX.sym("d", disturbance_size(vehicle)), ca.SX.sym("dt")

    def ode(xs):
        q, v = xs[:nq], xs[nq:]
        return ca.vertcat(vehicle.configuration_rate(q, v),
                          _acceleration(vehicle, act, q, v, u, d))

    if step == "euler":        # semi-implicit, as ocp.model._euler
        q, v = x[:nq], x[nq:]
        v_next = v + _acceleration(vehicle, act, q, v, u, d) * dt
        x_next = ca.vertcat(vehicle.integrate(q, v_next * dt), v_next)
    else:                      # classical RK4 on the ambient ODE, as ocp.model._rk4
        k1 = ode(x)
        k2 = ode(x + dt / 2 * k1)
        k3 = ode(x + dt / 2 * k2)
        k4 = ode(x + dt * k3)
        xn = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x_next = ca.vertcat(lie.normalize(xn[:nq]), xn[nq:])
    one = ca.Function(f"mpc_F1_{step}", [x, u, d, dt], [x_next])
    xs = x
    for _ in range(substeps):
        xs = one(xs, u, d, dt / substeps)
    return ca.Function(f"mpc_F_{step}", [x, u, d, dt], [xs], ["x", "u", "d", "dt"],
                       ["x_next"])


def state_error(vehicle: Vehicle, x, x_ref):
    """e(x, x_ref) (ndx): position (I), attitude vee(R_r^T R - R^T R_r)/2, joints, v."""
    nq = vehicle.nq
    R = lie.quat_to_R(x[3:7])
    R_r = lie.quat_to_R(x_ref[3:7])
    E = ca.mtimes(R_r.T, R) - ca.mtimes(R.T, R_r)
    e_R = 0.5 * ca.vertcat(E[2, 1], E[0, 2], E[1, 0])
    return ca.vertcat(x[0:3] - x_ref[0:3], e_R, x[7:nq] - x_ref[7:nq], x[nq:] - x_ref[nq:])


def barrier(z, mu, delta):
    """(B, B', B'') of the relaxed log barrier at z (see module docstring)."""
    inside = z >= delta
    zs = ca.fmax(z, delta)
    B = ca.if_else(inside, -mu * ca.log(zs),
                   mu * (((z - 2 * delta) / delta) ** 2 - 1) / 2 - mu * ca.log(delta))
    dB = ca.if_else(inside, -mu / zs, mu * (z - 2 * delta) / delta ** 2)
    ddB = ca.if_else(inside, mu / zs ** 2, mu / delta ** 2)
    return B, dB, ddB


def _state_rows(pb: Problem, kinds: tuple[str, ...], x, beta):
    """Scaled g_i(x) / s_i of the path kinds with bound values beta (parameters): the rows of
    path_constraints at pb's own bounds, shifted to beta (as ocp.csolver.adapter does)."""
    from dataclasses import replace

    b = replace(pb.bounds, tilt_max=pb.bounds.tilt_max or 1.0,
                body_floor=pb.bounds.body_floor or 0.0, ee_floor=pb.bounds.ee_floor or 0.0)
    full = pb.with_(bounds=b)
    g_all = dict(zip(PATH_KINDS, path_constraints(full, x)))
    b0 = {"tilt_max": math.cos(b.tilt_max), "body_floor": b.body_floor,
          "ee_floor": b.ee_floor}
    return [(g_all[k] + b0[k] - beta[j]) / SCALE[k] for j, k in enumerate(kinds)]


@dataclass(frozen=True)
class MpcStructure:
    """Everything the compiled code depends on."""

    problem: Problem       #: vehicle, actuation (bounds and targets are not used)
    knots: int
    step: str
    kinds: tuple[str, ...]
    substeps: int = 1
    #: with step 'rk4': the first ``fine_knots`` knots use RK4, the rest semi-implicit Euler
    #: (None: all RK4); the near knots decide the first control.
    fine_knots: int | None = None

    def split(self) -> list[tuple[str, int]]:
        """(step, number of knots) of the horizon's parts, in order."""
        if self.step != "rk4" or self.fine_knots is None or self.fine_knots >= self.knots:
            return [(self.step, self.knots)]
        return [("rk4", self.fine_knots), ("euler", self.knots - self.fine_knots)]

    @property
    def key(self) -> str:
        pb = self.problem
        return repr(("mpc-v3", pb.vehicle.key, pb.actuation, self.knots, self.step,
                     self.kinds, self.substeps, self.fine_knots))


def _stage_terms(st: MpcStructure, x, u, r, G, terminal: bool):
    """(residual, barrier rows) of one knot."""
    pb = st.problem
    veh, act = pb.vehicle, pb.actuation
    RL, GL = ref_layout(veh, act), global_layout(veh, act, st.kinds)
    x_ref, u_ref, ee_ref = RL.part(r, "x"), RL.part(r, "u"), RL.part(r, "ee")
    sc = ca.vertcat(*([ca.sqrt(RL.part(r, "scale"))] * veh.nv), ca.DM.ones(veh.nv))
    e = sc * state_error(veh, x, x_ref)
    p_ee = veh.ee_position(x[:veh.nq])
    if terminal:
        res = ca.vertcat(ca.sqrt(GL.part(G, "w_x_N")) * e,
                         ca.sqrt(GL.part(G, "w_ee_N") * RL.part(r, "ee_factor"))
                         * (p_ee - ee_ref))
    else:
        res = ca.vertcat(ca.sqrt(GL.part(G, "w_x")) * e,
                         ca.sqrt(GL.part(G, "w_u") * RL.part(r, "scale")) * (u - u_ref),
                         ca.sqrt(GL.part(G, "w_ee") * RL.part(r, "ee_factor"))
                         * (p_ee - ee_ref))
    rows = _state_rows(pb, st.kinds, x, GL.part(G, "beta"))
    if not terminal:
        lo, hi = GL.part(G, "u_min"), GL.part(G, "u_max")
        for j in range(act.nu):
            s = SCALE["thrust"] if j < act.n_thrusters else SCALE["torque"]
            rows += [(u[j] - lo[j]) / s, (hi[j] - u[j]) / s]
    return res, rows


def _lq(st: MpcStructure, x, u, r, G, dx, du, terminal: bool):
    """GN cost model of one knot in the tangent space: (H, g, l) over z = (dx, du)."""
    veh = st.problem.vehicle
    GL = global_layout(veh, st.problem.actuation, st.kinds)
    xp = veh.retract(x, dx)
    z = ca.vertcat(dx, du) if not terminal else dx
    zero = ca.DM.zeros(z.shape[0])
    res, rows = _stage_terms(st, xp, u + du if not terminal else u, r, G, terminal)
    J = ca.substitute(ca.jacobian(res, z), z, zero)
    r0 = ca.substitute(res, z, zero)
    H = 2 * ca.mtimes(J.T, J)
    g = 2 * ca.mtimes(J.T, r0)
    l = ca.sumsqr(r0)
    mu, delta = GL.part(G, "mu"), GL.part(G, "delta")
    for row in rows:
        gz = ca.substitute(ca.jacobian(row, z), z, zero)
        B, dB, ddB = barrier(ca.substitute(row, z, zero), mu, delta)
        H += ddB * ca.mtimes(gz.T, gz)
        g += dB * gz.T
        l += B
    return H, g, l


def stage_block(st: MpcStructure, step: str | None = None) -> ca.Function:
    """(x, u, x_next, r, G) -> one riccati.c stage block [A, B, f, Q, S, R, qx, qu, l]."""
    pb = st.problem
    veh, act = pb.vehicle, pb.actuation
    NX, NU, NDX = veh.nx, act.nu, veh.ndx
    RL, GL = ref_layout(veh, act), global_layout(veh, act, st.kinds)
    x, u, xn = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("xn", NX)
    r, G = ca.SX.sym("r", RL.size), ca.SX.sym("G", GL.size)
    dx, du = ca.SX.sym("dx", NDX), ca.SX.sym("du", NU)
    F = step_function(veh, act, step or st.step, st.substeps)
    d, dt = GL.part(G, "d"), GL.part(G, "dt")
    Fp = F(veh.retract(x, dx), u + du, d, dt)
    F0 = F(x, u, d, dt)
    T_F = veh.tangent_map(F0)
    zero = ca.DM.zeros(NDX + NU)
    dz = ca.vertcat(dx, du)
    A = ca.mtimes(T_F, ca.substitute(ca.jacobian(Fp, dx), dz, zero))
    B = ca.mtimes(T_F, ca.substitute(ca.jacobian(Fp, du), dz, zero))
    f = ca.mtimes(veh.tangent_map(xn), F0 - xn)
    H, g, l = _lq(st, x, u, r, G, dx, du, terminal=False)
    Q, S, R = H[:NDX, :NDX], H[NDX:, :NDX], H[NDX:, NDX:]
    block = ca.vertcat(ca.vec(A), ca.vec(B), f, ca.vec(Q), ca.vec(S), ca.vec(R),
                       g[:NDX], g[NDX:], l)
    assert block.shape[0] == stage_length(NDX, NU)
    return ca.Function("mpc_block", [x, u, xn, r, G], [ca.densify(ca.cse(block))])


def terminal_block(st: MpcStructure) -> ca.Function:
    """(x, r, G) -> [P_N, p_N, l_N]."""
    pb = st.problem
    veh, act = pb.vehicle, pb.actuation
    RL, GL = ref_layout(veh, act), global_layout(veh, act, st.kinds)
    x, r, G = ca.SX.sym("x", veh.nx), ca.SX.sym("r", RL.size), ca.SX.sym("G", GL.size)
    dx = ca.SX.sym("dx", veh.ndx)
    H, g, l = _lq(st, x, ca.DM.zeros(act.nu), r, G, dx, None, terminal=True)
    return ca.Function("mpc_term", [x, r, G], [ca.densify(ca.vertcat(ca.vec(H), g, l))])


def evaluate_function(st: MpcStructure) -> ca.Function:
    """(X, U, R, G) -> stage blocks (L x N), terminal block: the LQ data at (X, U)."""
    pb = st.problem
    veh, act = pb.vehicle, pb.actuation
    N = st.knots
    RL, GL = ref_layout(veh, act), global_layout(veh, act, st.kinds)
    X, U = ca.MX.sym("X", veh.nx, N + 1), ca.MX.sym("U", act.nu, N)
    R, G = ca.MX.sym("R", RL.size, N + 1), ca.MX.sym("G", GL.size)
    parts, k = [], 0
    for step, n in st.split():
        parts.append(stage_block(st, step).map(n)(X[:, k:k + n], U[:, k:k + n],
                                                  X[:, k + 1:k + n + 1], R[:, k:k + n], G))
        k += n
    stage = ca.horzcat(*parts)
    term = terminal_block(st)(X[:, N], R[:, N], G)
    return ca.Function("mpc_eval", [X, U, R, G], [ca.densify(stage), ca.densify(term)],
                       ["X", "U", "R", "G"], ["stage", "term"])


def retract_function(st: MpcStructure) -> ca.Function:
    """(X, dX) -> X (+) dX at every knot."""
    veh = st.problem.vehicle
    xs, dxs = ca.SX.sym("x", veh.nx), ca.SX.sym("dx", veh.ndx)
    one = ca.Function("retract", [xs, dxs], [veh.retract(xs, dxs)])
    X, dX = ca.MX.sym("X", veh.nx, st.knots + 1), ca.MX.sym("dX", veh.ndx, st.knots + 1)
    return ca.Function("mpc_retract", [X, dX], [one.map(st.knots + 1)(X, dX)])


def rows_function(st: MpcStructure) -> ca.Function:
    """(x, G) -> unscaled state rows g_i(x) >= 0 of the path kinds (for the margins)."""
    pb = st.problem
    GL = global_layout(pb.vehicle, pb.actuation, st.kinds)
    x, G = ca.SX.sym("x", pb.vehicle.nx), ca.SX.sym("G", GL.size)
    rows = _state_rows(pb, st.kinds, x, GL.part(G, "beta"))
    out = ca.vertcat(*[row * SCALE[k] for row, k in zip(rows, st.kinds)]) if rows else \
        ca.DM.zeros(0)
    return ca.Function("mpc_rows", [x, G], [out])


def ee_function(vehicle: Vehicle) -> ca.Function:
    q = ca.SX.sym("q", vehicle.nq)
    return ca.Function("p_ee", [q], [vehicle.ee_position(q)])


def mass_matrix_function(vehicle: Vehicle) -> ca.Function:
    """M(q) of the vehicle (the acceleration is affine in tau: M^-1 = d a / d tau)."""
    q, v, tau = ca.SX.sym("q", vehicle.nq), ca.SX.sym("v", vehicle.nv), \
        ca.SX.sym("tau", vehicle.nv)
    Minv = ca.jacobian(vehicle.fd(q, v, tau), tau)
    Minv = ca.substitute(Minv, ca.vertcat(v, tau), ca.DM.zeros(2 * vehicle.nv))
    return ca.Function("Minv", [q], [Minv])

