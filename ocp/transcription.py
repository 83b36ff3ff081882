"""Transcription of a :class:`ocp.problem.Problem` into a nonlinear program (NLP).

Decision vector, in stage order (what fatrop's structure detection expects):
``w = [x_0, u_0, x_1, u_1, ..., u_{N-1}, x_N]`` (+ collocation states, + T if free), with
x = (q, v) the state of the vehicle's free flyer and joints (unit quaternion kept by the
steps); every size comes from ``pb.vehicle`` and ``pb.actuation``.

* ``multiple shooting``: ``x_{k+1} = F(x_k, u_k, dt)`` with F the semi-implicit Euler or RK4
  step of :mod:`ocp.model`;
* ``collocation``: Legendre collocation of degree 3 on the ambient ODE of :mod:`ocp.model`
  (three collocation states per interval, continuity at the knots).

Path constraints (inequalities ``g >= 0``): tilt ``R_IB[2, 2] - cos(tilt_max)``, body
height ``z - body_floor``, end-effector height ``z_ee - ee_floor``; box bounds on u and the
joint angles are variable bounds.  Equalities: the initial state, the dynamics, v_N = 0 if
asked.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import costs
from .model import discrete_step, hover, ode
from .problem import OcpError, Problem
from .stage import PATH_KINDS, path_bound, path_row

TRANSCRIPTIONS = ("shooting", "collocation")
_COLLOCATION_DEGREE = 3


@dataclass
class Nlp:
    """An NLP in CasADi's nlpsol form plus the maps back to states and controls."""

    nlp: dict
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    equality: list[bool]
    x_index: np.ndarray            #: (N+1, nx) positions of x_k in w
    u_index: np.ndarray            #: (N, nu) positions of u_k in w
    time_index: int | None = None  #: position of T in w (free final time)
    extra: dict = field(default_factory=dict)

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float | None]:
        """(X (N+1, nx), U (N, nu), T or None) from a decision vector."""
        w = np.asarray(w, dtype=float).ravel()
        T = None if self.time_index is None else float(w[self.time_index])
        return w[self.x_index], w[self.u_index], T

    def pack(self, X: np.ndarray, U: np.ndarray, T: float | None = None,
             w_template: np.ndarray | None = None) -> np.ndarray:
        """Decision vector from X, U (and T); other entries from ``w_template`` or X."""
        n = self.lbx.size
        w = np.zeros(n) if w_template is None else np.array(w_template, dtype=float)
        w[self.x_index] = X
        w[self.u_index] = U
        if self.time_index is not None and T is not None:
            w[self.time_index] = T
        for idx, k in self.extra.get("collocation_index", []):
            w[idx] = X[k]      # collocation states start at the interval's first knot
        return w


class _Builder:
    """Accumulates variables and constraints in stage order."""

    def __init__(self) -> None:
        self.w: list = []
        self.lbx: list = []
        self.ubx: list = []
        self.g: list = []
        self.lbg: list = []
        self.ubg: list = []
        self.n = 0

    def var(self, name: str, size: int, lb=-np.inf, ub=np.inf) -> tuple[ca.MX, np.ndarray]:
        v = ca.MX.sym(name, size)
        self.w.append(v)
        self.lbx.append(np.broadcast_to(lb, size).astype(float))
        self.ubx.append(np.broadcast_to(ub, size).astype(float))
        idx = np.arange(self.n, self.n + size)
        self.n += size
        return v, idx

    def eq(self, expr) -> None:
        self.g.append(expr)
        self.lbg.append(np.zeros(expr.shape[0]))
        self.ubg.append(np.zeros(expr.shape[0]))

    def geq0(self, expr) -> None:
        self.g.append(expr)
        self.lbg.append(np.zeros(expr.shape[0]))
        self.ubg.append(np.full(expr.shape[0], np.inf))


def _x_bounds(pb: Problem) -> tuple[np.ndarray, np.ndarray]:
    nx, joints = pb.vehicle.nx, pb.vehicle.joint_q
    lb, ub = np.full(nx, -np.inf), np.full(nx, np.inf)
    if pb.bounds.joint_min is not None:
        lb[joints] = pb.bounds.joint_min
    if pb.bounds.joint_max is not None:
        ub[joints] = pb.bounds.joint_max
    return lb, ub


def path_kinds(pb: Problem) -> tuple[str, ...]:
    """The path kinds of :data:`ocp.stage.PATH_KINDS` whose bound ``pb`` sets."""
    return tuple(k for k in PATH_KINDS if getattr(pb.bounds, k) is not None)


def path_constraints(pb: Problem, x) -> list:
    """Inequalities g(x) >= 0 at one knot: tilt, body floor, end-effector floor
    (the rows of :func:`ocp.stage.path_rows` at ``pb``'s bounds, g = -c)."""
    kinds = path_kinds(pb)
    b = [path_bound(k, getattr(pb.bounds, k)) for k in kinds]
    return [path_row(pb.vehicle, k, x) - b[j] for j, k in enumerate(kinds)]


def _check_start(pb: Problem) -> None:
    """Refuse a start that already violates a path bound (no solver could fix it)."""
    violations = [float(g) for g in path_constraints(pb, ca.DM(np.asarray(pb.x0)))]
    if any(v < -1e-9 for v in violations):
        raise OcpError("the initial state violates a path bound (tilt or floor heights)")


def transcribe(pb: Problem, method: str = "shooting") -> Nlp:
    """The NLP of ``pb`` (see module docstring)."""
    if method not in TRANSCRIPTIONS:
        raise OcpError(f"unknown transcription '{method}' (choose {', '.join(TRANSCRIPTIONS)})")
    _check_start(pb)
    B = _Builder()
    N = pb.knots
    P = costs.knot_parameters(pb)
    r_run, r_term = costs.running_residual(pb), costs.terminal_residual(pb)
    u_lb, u_ub = pb.control_bounds()
    NX, NU = pb.vehicle.nx, pb.actuation.nu
    F = discrete_step(pb.vehicle, pb.actuation, pb.step)
    x_lb, x_ub = _x_bounds(pb)
    T = ca.MX(pb.horizon)
    xs, us, x_idx, u_idx, coll_idx = [], [], [], [], []
    x, idx = B.var("x0", NX, x_lb, x_ub)
    xs.append(x)
    x_idx.append(idx)
    time_sym = ca.MX.sym("T") if pb.free_time else None
    dt = (time_sym if pb.free_time else T) / N
    B.eq(x - ca.DM(pb.x0))
    J = 0
    for k in range(N):
        u, idx = B.var(f"u{k}", NU, u_lb, u_ub)
        us.append(u)
        u_idx.append(idx)
        J += ca.sumsqr(r_run(xs[k], u, dt, P[k]))
        if method == "shooting":
            x_end = F(xs[k], u, dt)
        else:
            x_end = _collocation_interval(B, pb, xs[k], u, dt, k, coll_idx)
        x, idx = B.var(f"x{k + 1}", NX, x_lb, x_ub)
        B.eq(x - x_end)
        if k > 0:          # stage k's path constraints after its gap (fatrop's layout)
            for g in path_constraints(pb, xs[k]):
                B.geq0(g)
        xs.append(x)
        x_idx.append(idx)
    for g in path_constraints(pb, xs[N]):
        B.geq0(g)
    J += ca.sumsqr(r_term(xs[N], P[N]))
    if pb.stationary_final:
        B.eq(xs[N][pb.vehicle.nq:])
    time_index = None
    if pb.free_time:
        B.w.append(time_sym)
        B.lbx.append(np.array([pb.time_bounds[0]]))
        B.ubx.append(np.array([pb.time_bounds[1]]))
        time_index = B.n
        B.n += 1
        J += pb.weights.time * time_sym
    nlp = {"x": ca.vertcat(*B.w), "f": J, "g": ca.vertcat(*B.g)}
    lbg, ubg = np.concatenate(B.lbg), np.concatenate(B.ubg)
    return Nlp(nlp=nlp, lbx=np.concatenate(B.lbx), ubx=np.concatenate(B.ubx), lbg=lbg,
               ubg=ubg, equality=[bool(e) for e in (lbg == ubg)], x_index=np.array(x_idx),
               u_index=np.array(u_idx), time_index=time_index,
               extra={"collocation_index": coll_idx, "method": method})


def _collocation_interval(B: _Builder, pb: Problem, x_start, u, dt, k: int, coll_idx: list):
    """Legendre collocation of degree 3 over one interval; returns the interval's end state."""
    d = _COLLOCATION_DEGREE
    tau = np.append(0, ca.collocation_points(d, "legendre"))
    C, D = np.zeros((d + 1, d + 1)), np.zeros(d + 1)
    for j in range(d + 1):
        basis = np.poly1d([1.0])
        for r in range(d + 1):
            if r != j:
                basis *= np.poly1d([1, -tau[r]]) / (tau[j] - tau[r])
        D[j] = basis(1.0)
        dbasis = np.polyder(basis)
        for r in range(d + 1):
            C[j, r] = dbasis(tau[r])
    f = ode(pb.vehicle, pb.actuation)
    xc = []
    for j in range(d):
        v, idx = B.var(f"xc{k}_{j}", pb.vehicle.nx)
        xc.append(v)
        coll_idx.append((idx, k))
    x_end = D[0] * x_start
    for j in range(1, d + 1):
        xp = C[0, j] * x_start + sum(C[r, j] * xc[r - 1] for r in range(1, d + 1))
        B.eq(dt * f(xc[j - 1], u) - xp)
        x_end = x_end + D[j] * xc[j - 1]
    return x_end


def initial_guess(pb: Problem, nlp: Nlp, X: np.ndarray | None = None,
                  U: np.ndarray | None = None) -> np.ndarray:
    """Warm start: hover everywhere (x_k = x_0, u_k = u_h) unless X, U are given."""
    N = pb.knots
    if X is None:
        X = np.tile(np.asarray(pb.x0), (N + 1, 1))
    if U is None:
        U = np.tile(np.clip(hover(pb.vehicle, pb.actuation), *pb.control_bounds()), (N, 1))
    return nlp.pack(X, U, pb.horizon if pb.free_time else None)
