"""The outcome of a solve: trajectories, solver report, checks done on the solution itself.

Everything reported is recomputed from the returned X, U (never trusted from the solver):
the cost J (:mod:`ocp.costs`), the largest violation of the dynamics (the shooting defects
``x_{k+1} - F(x_k, u_k)`` with the problem's step) and of every bound, the end-effector
error at each target, and the list of bounds active at the optimum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from . import costs
from .model import discrete_step
from .plots import plot_solution
from .problem import Problem
from .transcription import path_constraints

#: A bound is reported active when the solution lies within this of it (relative units).
ACTIVE_TOL = 1e-4


@dataclass
class Solution:
    """Optimal (or best-found) motion and the solver's honest report."""

    problem: Problem
    X: np.ndarray              #: (N+1, nx) states (q, v)
    U: np.ndarray              #: (N, nu) controls (thrusts N, joint torques N m)
    horizon: float             #: T, s
    solver: str
    status: str                #: the solver's own status word
    success: bool
    iterations: int
    solve_time_s: float
    extra: dict = field(default_factory=dict)
    #: how it was reached, for the reader (e.g. solver auto's hand-over); not in summary()
    notes: list[str] = field(default_factory=list)

    @property
    def t(self) -> np.ndarray:
        return np.linspace(0.0, self.horizon, self.problem.knots + 1)

    @property
    def q(self) -> np.ndarray:
        return self.X[:, :self.problem.vehicle.nq]

    @property
    def v(self) -> np.ndarray:
        return self.X[:, self.problem.vehicle.nq:]

    @property
    def thrust(self) -> np.ndarray:
        """(N, n_thrusters) thruster forces, N."""
        return self.U[:, self.problem.actuation.thrust]

    @property
    def joint_torque(self) -> np.ndarray:
        """(N, n_joints) joint torques, N m."""
        return self.U[:, self.problem.actuation.torque]

    def ee_position(self) -> np.ndarray:
        """(N+1, 3) end-effector positions p_ee_I, m."""
        f = _ee_function(self.problem)
        return np.array(f(self.q.T)).T

    def cost(self) -> float:
        return evaluate_cost(self.problem, self.X, self.U, self.horizon)

    def max_defect(self) -> float:
        return max_dynamics_defect(self.problem, self.X, self.U, self.horizon)

    def ee_errors(self) -> list[float]:
        """Distance (m) between the end effector and each target at its knot."""
        p = self.ee_position()
        out = []
        for tg in self.problem.targets:
            k = tg.knot(self.horizon, self.problem.knots)
            out.append(float(np.linalg.norm(p[k] - np.asarray(tg.position))))
        return out

    def summary(self) -> dict:
        """The figures of summary.json."""
        viol, active = bound_report(self.problem, self.X, self.U)
        errs = self.ee_errors()
        return {
            "problem": self.problem.name, "solver": self.solver, "status": self.status,
            "success": bool(self.success), "iterations": int(self.iterations),
            "solve_time_s": float(self.solve_time_s), "cost": float(self.cost()),
            "ee_final_error_m": float(errs[-1]), "ee_target_errors_m": errs,
            "max_constraint_violation": float(max(viol, self.max_defect())),
            "max_dynamics_defect": float(self.max_defect()),
            "max_bound_violation": float(viol), "active_bounds": active,
            "horizon_s": float(self.horizon), "knots": int(self.problem.knots),
            "step": self.problem.step, "vehicle": self.problem.vehicle.name,
            "n_thrusters": int(self.problem.actuation.n_thrusters), **self.extra,
        }


def _ee_function(pb: Problem) -> ca.Function:
    q = ca.SX.sym("q", pb.vehicle.nq)
    return ca.Function("p_ee", [q], [pb.vehicle.ee_position(q)]).map(pb.knots + 1)


def evaluate_cost(pb: Problem, X: np.ndarray, U: np.ndarray, horizon: float) -> float:
    """J of the module :mod:`ocp.costs` (plus w_T T for a free final time)."""
    N, dt = pb.knots, horizon / pb.knots
    P = costs.knot_parameters(pb)
    r_run, r_term = costs.running_residual(pb), costs.terminal_residual(pb)
    J = sum(float(ca.sumsqr(r_run(X[k], U[k], dt, P[k]))) for k in range(N))
    J += float(ca.sumsqr(r_term(X[N], P[N])))
    if pb.free_time:
        J += pb.weights.time * horizon
    return J


def max_dynamics_defect(pb: Problem, X: np.ndarray, U: np.ndarray, horizon: float) -> float:
    """max_k |x_{k+1} - F(x_k, u_k, dt)|_inf with the problem's step (collocation included)."""
    F = discrete_step(pb.vehicle, pb.actuation, pb.step).map(pb.knots)
    Xn = np.array(F(X[:-1].T, U.T, horizon / pb.knots)).T
    return float(np.abs(Xn - X[1:]).max())


def bound_report(pb: Problem, X: np.ndarray, U: np.ndarray) -> tuple[float, list[str]]:
    """(largest bound violation, names of active bounds) measured on the solution."""
    b, act, joints = pb.bounds, pb.actuation, pb.vehicle.joint_q
    lb, ub = pb.control_bounds()
    f_max = float(np.max(ub[act.thrust]))
    viol, active = 0.0, []

    def check(name: str, slack: np.ndarray, scale: float) -> None:
        nonlocal viol
        viol = max(viol, float(np.max(-slack, initial=0.0)))
        if np.any(slack <= ACTIVE_TOL * max(scale, 1.0)):
            active.append(name)

    check("thrust_min", U[:, act.thrust] - lb[act.thrust], f_max)
    check("thrust_max", ub[act.thrust] - U[:, act.thrust], f_max)
    check("torque_max", ub[act.torque] - np.abs(U[:, act.torque]),
          float(np.max(ub[act.torque])))
    if b.joint_min is not None:
        check("joint_min", X[:, joints] - np.asarray(b.joint_min), math.pi)
    if b.joint_max is not None:
        check("joint_max", np.asarray(b.joint_max) - X[:, joints], math.pi)
    names = [n for n, on in (("tilt_max", b.tilt_max), ("body_floor", b.body_floor),
                             ("ee_floor", b.ee_floor)) if on is not None]
    if names:
        G = np.array([[float(g) for g in path_constraints(pb, ca.DM(x))] for x in X[1:]])
        for j, name in enumerate(names):
            check(name, G[:, j], 1.0)
    return viol, active


#: File names of a solution and of a failed solve's partial results (same keys).
NAMES = {"npz": "trajectory.npz", "summary": "summary.json", "figure": "trajectory.png",
         "html": "trajectory.html"}
PARTIAL_NAMES = {k: v.replace(".", ".partial.", 1) for k, v in NAMES.items()}
#: Folders of the closed-loop runs of a trajectory (``qm-pin optimize --track``): they
#: describe that trajectory, so a new optimum drops those of the old one.
TRACKING_FOLDERS = ("track", "track_mpc")


def save(sol: Solution, out_dir: str | Path, failed: bool = False, html=None,
         summary: dict | None = None) -> dict[str, Path]:
    """Write trajectory.npz, summary.json and trajectory.png (and the HTML) into ``out_dir``.

    The files are staged under temporary names and renamed together at the end
    (:class:`qm_pin.infra.atomic.OutputSet`): an exception or a signal on the way leaves
    ``out_dir`` as it was.  ``failed``: the best-found motion goes under ``PARTIAL_NAMES``
    (summary ``"status": "failed"``, the solver's word in ``"solver_status"``), never over
    a previous optimum.  A successful save removes the files of earlier runs that it does
    not write itself (a failed run's partial files, the HTML after ``html=None``, the
    closed-loop runs ``track``/``track_mpc`` of an earlier trajectory).
    ``html(arrays, path)``, when given, writes the viewer's page of the trajectory.
    """
    from qm_pin.infra.atomic import OutputSet, save_json, save_npz

    names = PARTIAL_NAMES if failed else NAMES
    summary = dict(sol.summary() if summary is None else summary)
    if failed:
        summary = {**summary, "status": "failed", "solver_status": summary["status"]}
    targets = np.array([tg.position for tg in sol.problem.targets], dtype=float)
    veh, layout = sol.problem.vehicle, sol.problem.actuation.layout
    arrays = dict(t=sol.t, q=sol.q, v=sol.v, thrust=sol.thrust, joint_torque=sol.joint_torque,
                  ee_position=sol.ee_position(), targets=targets, vehicle=np.array(veh.name),
                  urdf_sha256=np.array(veh.urdf_sha256))
    if veh.params is None:          # another vehicle: what the viewer needs to draw it
        arrays.update(urdf_xml=np.array(veh.urdf_xml),
                      thruster_position_B=np.array([t.position_B for t in layout.thrusters]),
                      thruster_axis_B=np.array([t.axis_B for t in layout.thrusters]))
    keys = ("npz", "summary", "figure") + (("html",) if html is not None else ())
    stale = tuple(PARTIAL_NAMES.values()) + (() if failed else tuple(NAMES.values())
                                             + TRACKING_FOLDERS)
    with OutputSet(out_dir, stale=stale) as outs:
        save_npz(outs.stage(names["npz"]), arrays)
        save_json(outs.stage(names["summary"]), summary)
        plot_solution(sol, outs.stage(names["figure"]))
        if html is not None:
            html(arrays, outs.stage(names["html"]))
    return {k: outs.final(names[k]) for k in keys}
