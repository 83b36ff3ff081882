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

Every part is a term of the stage layer (:mod:`ocp.stage`: state, control and end-effector
tracking, the barrier) and the LQ data are the layer's (:func:`ocp.stage.lq_function`, gap
through the difference of :mod:`ocp.lie`).
F is the vehicle's step (:func:`ocp.stage.step_function`) with a constant
generalised-force disturbance d = (f_I (3, in I), m_B (3, in B), tau_j (n_j)) added to the
actuation: ``a = fd(q, v, S u + [R_IB^T f_I, m_B, tau_j])``.  d is the estimate of
:mod:`ocp.mpc.estimator` (offset-free tracking).

Parameters (no recompilation when they change): per knot r_k = (x_ref, u_ref, p_ee_ref);
global G = (dt, d, W_x, W_u, w_ee, terminal W_x, terminal w_ee, bounds, mu, delta).  The
compiled code depends on the vehicle, the step, N and which inequality kinds are on.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from qm_pin.sim.layout import Layout

from .. import stage as S
from ..actuation import ThrusterActuation
from ..problem import Problem
from ..stage import PATH_KINDS, barrier, disturbance_size, generalized_disturbance, state_error
from ..vehicle import Vehicle

__all__ = ["PATH_KINDS", "SCALE", "MpcStructure", "barrier", "disturbance_size",
           "ee_function", "evaluate_function", "generalized_disturbance", "global_layout",
           "mass_matrix_function", "ref_layout", "retract_function", "rows_function",
           "stage_model", "state_error", "step_function"]
#: Row scales s_i of the barrier (units of g_i): N for thrust, N m for torque, cos(tilt)
#: for tilt, m for the floors.
SCALE = {"thrust": 1.0, "torque": 0.5, "tilt_max": 0.1, "body_floor": 0.05,
         "ee_floor": 0.01}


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


def step_function(vehicle: Vehicle, act: ThrusterActuation, step: str,
                  substeps: int = 1) -> ca.Function:
    """F(x, u, d, dt) -> x+: ``substeps`` steps of dt / substeps of the one step of
    :func:`ocp.stage.step_function`, with the disturbance d."""
    return S.step_function(vehicle, act, step, True, substeps)


def _state_rows(pb: Problem, kinds: tuple[str, ...], x, beta):
    """Scaled g_i(x) / s_i >= 0 of the path kinds with bound values beta (parameters): the
    rows of :func:`ocp.stage.path_rows` (c = -g)."""
    c = S.path_rows(pb.vehicle, kinds, x, beta)
    return [-c[j] / SCALE[k] for j, k in enumerate(kinds)]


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


def _terms(st: MpcStructure, x, u, r, G, terminal: bool) -> tuple[list, list]:
    """(cost terms, barrier rows) of one knot: the tracking residuals of the module
    docstring and the scaled inequality rows of the relaxed log barrier."""
    pb = st.problem
    veh, act = pb.vehicle, pb.actuation
    RL, GL = ref_layout(veh, act), global_layout(veh, act, st.kinds)
    x_ref, u_ref, ee_ref = RL.part(r, "x"), RL.part(r, "u"), RL.part(r, "ee")
    sc = ca.vertcat(*([ca.sqrt(RL.part(r, "scale"))] * veh.nv), ca.DM.ones(veh.nv))
    suffix = "_N" if terminal else ""
    terms = [S.StateTracking(ca.sqrt(GL.part(G, "w_x" + suffix)), reference=x_ref,
                             row_scale=sc)]
    if not terminal:
        terms.append(S.ControlRegularization(ca.sqrt(GL.part(G, "w_u") * RL.part(r, "scale")),
                                             reference=u_ref))
    terms.append(S.EePosition(ca.sqrt(GL.part(G, "w_ee" + suffix) * RL.part(r, "ee_factor")),
                              target=ee_ref))
    rows = _state_rows(pb, st.kinds, x, GL.part(G, "beta"))
    if not terminal:
        lo, hi = GL.part(G, "u_min"), GL.part(G, "u_max")
        for j in range(act.nu):
            s = SCALE["thrust"] if j < act.n_thrusters else SCALE["torque"]
            rows += [(u[j] - lo[j]) / s, (hi[j] - u[j]) / s]
    return terms, rows


def stage_model(st: MpcStructure, step: str | None = None) -> S.StageModel:
    """The MPC's stages on the layer: p = (r_k, G), p_N = (r_N, G); dynamics with the
    disturbance d of G, tracking terms and the relaxed log barrier (module docstring)."""
    pb = st.problem
    veh, act = pb.vehicle, pb.actuation
    RL, GL = ref_layout(veh, act), global_layout(veh, act, st.kinds)
    x, u = ca.SX.sym("x", veh.nx), ca.SX.sym("u", act.nu)
    p = ca.SX.sym("p", RL.size + GL.size)
    r, G = p[:RL.size], p[RL.size:]
    F = step_function(veh, act, step or st.step, st.substeps)
    mu, delta = GL.part(G, "mu"), GL.part(G, "delta")
    fn = ca.Function
    out = {}
    for terminal in (False, True):
        terms, rows = _terms(st, x, u, r, G, terminal)
        pt = S.Point(veh, act, x, None if terminal else u)
        args = [x, p] if terminal else [x, u, p]
        out[terminal] = (fn("r", args, [S.residual(terms, pt)]),
                         fn("z", args, [ca.vertcat(*rows), mu, delta]) if rows else None)
    return S.vehicle_model(
        veh, act.nu, dynamics=fn("F", [x, u, p], [F(x, u, GL.part(G, "d"), GL.part(G, "dt"))]),
        running=out[False][0], terminal=out[True][0], barrier=out[False][1],
        terminal_barrier=out[True][1])


def evaluate_function(st: MpcStructure) -> ca.Function:
    """(X, U, R, G) -> stage blocks (L x N), terminal block: the LQ data at (X, U)."""
    pb = st.problem
    veh, act = pb.vehicle, pb.actuation
    N = st.knots
    RL, GL = ref_layout(veh, act), global_layout(veh, act, st.kinds)
    X, U = ca.MX.sym("X", veh.nx, N + 1), ca.MX.sym("U", act.nu, N)
    R, G = ca.MX.sym("R", RL.size, N + 1), ca.MX.sym("G", GL.size)
    n_p = RL.size + GL.size
    parts, k = [], 0
    for step, n in st.split():
        lq = S.lq_function(stage_model(st, step), n_p)
        parts.append(lq.map(n)(X[:, k:k + n], U[:, k:k + n], X[:, k + 1:k + n + 1],
                               ca.vertcat(R[:, k:k + n], ca.repmat(G, 1, n))))
        k += n
    stage = ca.horzcat(*parts)
    term = S.terminal_lq_function(stage_model(st), n_p)(X[:, N], ca.vertcat(R[:, N], G))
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

