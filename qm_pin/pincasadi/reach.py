"""End-effector reach OCP for any multirotor manipulator: a URDF plus a thruster layout.

The canonical reach problem of :mod:`ocp.canonical`, written for a generic vehicle (the ``ocp``
package is tied to the paper's quadrotor: 9/8 coordinates, four thrusts).  State
x = (q, v) (Pinocchio's coordinates), controls u = (f (n thrusts, N), tau_j (joint torques,
N m)).  Semi-implicit Euler multiple shooting on N steps of dt = T / N:

    v_{k+1} = v_k + dt a(q_k, v_k, u_k),     q_{k+1} = q_k (+) dt v_{k+1}

(Crocoddyl's IntegratedActionModelEuler), with the generalised force
``tau = [A f; tau_j]`` (A of :func:`~qm_pin.pincasadi.thrusters.allocation_matrix`) and
``a = aba(q, v, tau)``.  Objective:

    J = sum_k dt (w_F ||f_k - f_h||^2 + w_tau ||tau_k - tau_h||^2 + w_v ||v_k||^2)
        + w_p ||p_ee(q_N) - p*||^2 + w_vN ||v_N||^2

with (f_h, tau_h) the static hover trim at the start (least-norm thrusts).  Bounds
f_min <= f <= f_max (per thruster), |tau_j| <= tau_max.  Solved by IPOPT (exact Hessian).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .. import checks as C
from ..errors import QmPinError
from .thrusters import ThrusterLayout, allocation_matrix


class ReachError(QmPinError):
    """The reach problem is malformed, or IPOPT did not converge."""


@dataclass(frozen=True)
class ReachProblem:
    """Target, horizon and weights (defaults: the canonical problem of :mod:`ocp.canonical`)."""

    target: tuple[float, float, float] = (0.6, -0.3, 0.4)  #: p*, m, in the world frame
    horizon: float = 2.0         #: T, s
    knots: int = 50              #: N
    w_thrust: float = 1.0        #: w_F, 1/(N^2 s)
    w_torque: float = 10.0       #: w_tau, 1/((N m)^2 s)
    w_velocity: float = 0.01     #: w_v
    w_position: float = 1e4      #: w_p, 1/m^2
    w_final_velocity: float = 100.0  #: w_vN

    def __post_init__(self) -> None:
        target = C.vector("target", self.target, 3)
        for x in target:
            C.number("target", x, -C.MAX_LENGTH, C.MAX_LENGTH, unit="m")
        C.number("horizon", self.horizon, 0.0, C.MAX_HORIZON, lo_open=True, unit="s")
        C.integer("knots", self.knots, 2, C.MAX_KNOTS)
        for name in ("w_thrust", "w_torque", "w_velocity", "w_position", "w_final_velocity"):
            C.number(name, getattr(self, name), 0.0, 1e12)

    @property
    def dt(self) -> float:
        return self.horizon / self.knots


@dataclass(frozen=True)
class Vehicle:
    """The dynamics hook of the OCP: everything the transcription needs from a model.

    ``acc(q, v, u) -> a`` (u = [f; tau_j]), ``integrate(q, dq) -> q (+) dq``,
    ``ee(q) -> p_ee_W`` (m); start ``q0`` at rest, hover trim ``u_hover``, bounds on u.
    """

    name: str
    acc: ca.Function
    integrate: ca.Function
    ee: ca.Function
    q0: np.ndarray
    u_hover: np.ndarray
    u_lb: np.ndarray
    u_ub: np.ndarray
    n_thrusters: int

    @property
    def nq(self) -> int:
        return self.acc.size1_in(0)

    @property
    def nv(self) -> int:
        return self.acc.size1_in(1)

    @property
    def nu(self) -> int:
        return self.acc.size1_in(2)


def generalized_force_map(layout: ThrusterLayout, nv: int) -> np.ndarray:
    """S (nv x (n + nv - 6)): tau = S u for a free-flyer root, u = [f; tau_joints]."""
    n_j = nv - 6
    S = np.zeros((nv, layout.n + n_j))
    S[:6, :layout.n] = allocation_matrix(layout)
    S[6:, layout.n:] = np.eye(n_j)
    return S


def hover_trim(S: np.ndarray, g0: np.ndarray, n_thrusters: int) -> np.ndarray:
    """u_h with S u_h = g(q0) (generalised gravity), least-norm in the thrusts."""
    f_h = np.linalg.lstsq(S[:6, :n_thrusters], g0[:6], rcond=None)[0]
    if np.max(np.abs(S[:6, :n_thrusters] @ f_h - g0[:6])) > 1e-9 * max(1.0, np.abs(g0).max()):
        raise ReachError("the thrusters cannot hold the vehicle at hover at the start")
    return np.concatenate([f_h, g0[6:]])


def acceleration(fd: ca.Function, S: np.ndarray, nq: int) -> ca.Function:
    """acc(q, v, u) = fd(q, v, S u) as an SX Function."""
    nv, nu = S.shape
    q, v, u = ca.SX.sym("q", nq), ca.SX.sym("v", nv), ca.SX.sym("u", nu)
    a = fd(q, v, ca.mtimes(ca.DM(S), u))
    return ca.Function("acc", [q, v, u], [a], ["q", "v", "u"], ["a"])


def vehicle(name: str, fd: ca.Function, nle: ca.Function, integrate: ca.Function,
            ee: ca.Function, layout: ThrusterLayout, q0: np.ndarray,
            torque_max: np.ndarray) -> Vehicle:
    """A :class:`Vehicle` from forward dynamics fd(q, v, tau), nle(q, v) and a layout."""
    nq, nv = fd.size1_in(0), fd.size1_in(1)
    if nv < 6:
        raise ReachError("the reach OCP needs a free-flyer root (nv >= 6)")
    S = generalized_force_map(layout, nv)
    g0 = np.array(nle(q0, np.zeros(nv))).ravel()
    u_h = hover_trim(S, g0, layout.n)
    tmax = np.broadcast_to(np.asarray(torque_max, float), (nv - 6,))
    return Vehicle(name, acceleration(fd, S, nq), integrate, ee, np.asarray(q0, float), u_h,
                   np.r_[layout.f_min, -tmax], np.r_[layout.f_max, tmax], layout.n)


@dataclass
class ReachSolution:
    """Optimal trajectory: Q (N+1, nq), V (N+1, nv), U (N, nu), cost J, IPOPT status."""

    vehicle: str
    Q: np.ndarray
    V: np.ndarray
    U: np.ndarray
    cost: float
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    ee_final: np.ndarray
    target: np.ndarray
    t: np.ndarray

    def summary(self) -> str:
        err = np.linalg.norm(self.ee_final - self.target)
        return (f"{self.vehicle}: J = {self.cost:.9g}, |p_ee(T) - p*| = {err:.2e} m, "
                f"{self.iterations} IPOPT iterations, {self.solve_time_s:.2f} s ({self.status})")


def _cost(pb: ReachProblem, veh: Vehicle, V: list, U: list, q_N) -> ca.MX:
    dt, n = pb.dt, veh.n_thrusters
    u_h = ca.DM(veh.u_hover)
    J = 0
    for k in range(pb.knots):
        du = U[k] - u_h
        J += dt * (pb.w_thrust * ca.sumsqr(du[:n]) + pb.w_torque * ca.sumsqr(du[n:])
                   + pb.w_velocity * ca.sumsqr(V[k]))
    J += pb.w_position * ca.sumsqr(veh.ee(q_N) - ca.DM(pb.target))
    return J + pb.w_final_velocity * ca.sumsqr(V[-1])


def _step(veh: Vehicle, dt: float) -> ca.Function:
    """One semi-implicit Euler step (q, v, u) -> (q+, v+) as an SX Function."""
    q, v, u = ca.SX.sym("q", veh.nq), ca.SX.sym("v", veh.nv), ca.SX.sym("u", veh.nu)
    v_next = v + dt * veh.acc(q, v, u)
    q_next = veh.integrate(q, dt * v_next)
    return ca.Function("step", [q, v, u], [q_next, v_next])


def solve_reach(veh: Vehicle, pb: ReachProblem = ReachProblem(), tol: float = 1e-10,
                max_iter: int = 300, verbose: bool = False) -> ReachSolution:
    """Solve the reach OCP of ``pb`` for ``veh`` from hover at ``veh.q0`` (IPOPT)."""
    if pb.knots < 2 or not pb.horizon > 0:
        raise ReachError(f"need knots >= 2 and a positive horizon, got {pb.knots}, {pb.horizon}")
    if not np.all(np.isfinite(pb.target)) or len(pb.target) != 3:
        raise ReachError(f"the target must be 3 finite numbers (m), got {pb.target}")
    N, step = pb.knots, _step(veh, pb.dt)
    Q = [ca.MX.sym(f"q{k}", veh.nq) for k in range(N + 1)]
    V = [ca.MX.sym(f"v{k}", veh.nv) for k in range(N + 1)]
    U = [ca.MX.sym(f"u{k}", veh.nu) for k in range(N)]
    g = [Q[0] - ca.DM(veh.q0), V[0]]
    for k in range(N):
        q_next, v_next = step(Q[k], V[k], U[k])
        g += [Q[k + 1] - q_next, V[k + 1] - v_next]
    w = ca.vertcat(*[ca.vertcat(Q[k], V[k], U[k]) for k in range(N)], Q[N], V[N])
    nlp = {"x": w, "f": _cost(pb, veh, V, U, Q[N]), "g": ca.vertcat(*g)}
    lbx, ubx, w0 = _bounds_and_guess(veh, N)
    opts = {"expand": True, "print_time": False,
            "ipopt": {"tol": tol, "max_iter": max_iter, "print_level": 5 if verbose else 0,
                      "sb": "yes", "mu_strategy": "adaptive"}}
    solver = ca.nlpsol("reach", "ipopt", nlp, opts)
    t0 = time.perf_counter()
    res = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=0, ubg=0)
    elapsed = time.perf_counter() - t0
    return _solution(veh, pb, solver.stats(), np.array(res["x"]).ravel(), float(res["f"]),
                     elapsed)


def _bounds_and_guess(veh: Vehicle, N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    inf_x = np.full(veh.nq + veh.nv, np.inf)
    lbx = np.concatenate([np.r_[-inf_x, veh.u_lb]] * N + [-inf_x])
    ubx = np.concatenate([np.r_[inf_x, veh.u_ub]] * N + [inf_x])
    x0 = np.r_[veh.q0, np.zeros(veh.nv)]
    w0 = np.concatenate([np.r_[x0, np.clip(veh.u_hover, veh.u_lb, veh.u_ub)]] * N + [x0])
    return lbx, ubx, w0


def _solution(veh: Vehicle, pb: ReachProblem, stats: dict, w: np.ndarray, cost: float,
              elapsed: float) -> ReachSolution:
    nx, N = veh.nq + veh.nv, pb.knots
    stage = w[:N * (nx + veh.nu)].reshape(N, nx + veh.nu)
    X = np.vstack([stage[:, :nx], w[N * (nx + veh.nu):]])
    U = stage[:, nx:]
    status = str(stats.get("return_status", "unknown"))
    ee_final = np.array(veh.ee(X[-1, :veh.nq])).ravel()
    sol = ReachSolution(veh.name, X[:, :veh.nq], X[:, veh.nq:], U, cost, status,
                        bool(stats.get("success", False)), int(stats.get("iter_count", -1)),
                        elapsed, ee_final, np.asarray(pb.target, float),
                        np.linspace(0.0, pb.horizon, N + 1))
    return sol
