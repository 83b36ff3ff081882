"""An :class:`ocp.problem.Problem` as a :class:`ocp.stage.StageModel` (thin adapter).

Any vehicle: every size, slice and frame comes from ``pb.vehicle`` (:mod:`ocp.vehicle`) and
``pb.actuation`` (:mod:`ocp.actuation`).  Everything physical comes from the ocp modules
(one home each): the objective and dynamics of :func:`ocp.costs.stage_model` (the step of
:func:`ocp.stage.step_function`, the retraction of :meth:`ocp.vehicle.Vehicle.retract` and
its inverse), the path rows of :func:`ocp.stage.path_rows` (c <= 0).  Added here:

* control box rows ``u - u_max <= 0``, ``u_min - u <= 0`` (per thruster and joint, the
  limits of :meth:`ocp.problem.Problem.control_bounds`);
* joint-angle limits as state rows;
* ``stationary_final``: ``v_N = 0``; ``hard_target=True``: ``p_ee(x_N) = p*`` of the final
  target as an equality (its soft cost term dropped).

Stage parameters p_k = (dt, P_k, u_min, u_max, bound values) with P_k the target parameters
of :mod:`ocp.costs`: targets, x0 and bound values change without recompiling; the compiled
code depends only on the model, the weights, the step and which bounds are on.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .. import costs
from ..memo import BoundedCache
from ..model import hover
from ..problem import OcpError, Problem
from ..results import Solution
from ..stage import PATH_KINDS, StageModel, path_bound, path_rows
from ..transcription import path_constraints, path_kinds
from . import core

SOLVER_NAME = "csolver"


def control_bounds(pb: Problem) -> tuple[np.ndarray, np.ndarray]:
    """(u_min, u_max) per thruster and joint (scalar or per-entry bounds of ``pb.bounds``)."""
    return pb.control_bounds()


def _path_on(pb: Problem) -> list[str]:
    return list(path_kinds(pb))


def _joint_rows(pb: Problem) -> list[tuple[str, int, int]]:
    """(name, joint index, sign) of the joint-limit rows (sign +1: upper bound)."""
    b, out = pb.bounds, []
    for i in range(pb.vehicle.n_joints):
        if b.joint_max is not None:
            out.append((f"joint_max[{i + 1}]", i, 1))
        if b.joint_min is not None:
            out.append((f"joint_min[{i + 1}]", i, -1))
    return out


def bound_values(pb: Problem) -> np.ndarray:
    """The bound parameters of a knot: path bounds (cos tilt_max, floors), joint limits."""
    b = pb.bounds
    vals = [path_bound(n, getattr(b, n)) for n in _path_on(pb)]
    for _, i, sign in _joint_rows(pb):
        vals.append(b.joint_max[i] if sign > 0 else b.joint_min[i])
    return np.asarray(vals, dtype=float)


def _state_rows(pb: Problem, x, beta) -> tuple[list, list[str]]:
    """c(x) <= 0 rows of a knot: path bounds (:func:`ocp.stage.path_rows`) and joint limits;
    beta = bound_values(pb) as symbols, so the compiled code serves every bound value."""
    names = _path_on(pb)
    rows = path_rows(pb.vehicle, names, x, beta)
    joint_q = x[pb.vehicle.joint_q]
    for j, (name, i, sign) in enumerate(_joint_rows(pb), start=len(names)):
        rows.append(sign * (joint_q[i] - beta[j]))
        names.append(name)
    return rows, names


@dataclass(frozen=True)
class KeepOut:
    """A sphere that a frame's origin must stay out of: |p_I - center| >= radius (m).

    ``frame``: 'ee' (end effector) or 'body' (B's origin).  A user path constraint on a
    frame position, one row per knot: radius^2 - |p - center|^2 <= 0.
    """

    center: tuple[float, float, float]
    radius: float
    frame: str = "ee"

    def __post_init__(self) -> None:
        if self.frame not in ("ee", "body"):
            raise OcpError(f"keep-out frame must be 'ee' or 'body', got {self.frame!r}")
        if not (self.radius > 0 and len(self.center) == 3):
            raise OcpError(f"keep-out sphere needs a 3-vector center and a radius > 0 m, got "
                           f"{self.center}, {self.radius}")


def _frame_position(pb: Problem, x, frame: str):
    """p_I (m) of B's origin ('body': q[0:3]) or of the end effector ('ee') at state x."""
    return x[0:3] if frame == "body" else pb.vehicle.ee_position(x[:pb.vehicle.nq])


def _keep_out_rows(pb: Problem, x, keep_out: tuple[KeepOut, ...]) -> tuple[list, list[str]]:
    rows, names = [], []
    for i, ko in enumerate(keep_out):
        p_I = _frame_position(pb, x, ko.frame)
        d = p_I - ca.DM(ko.center)
        rows.append(ko.radius ** 2 - ca.dot(d, d))
        names.append(f"keep_out[{i}] ({ko.frame})")
    return rows, names


def _structure_key(pb: Problem, hard_target: bool, keep_out: tuple = ()) -> str:
    """What the compiled code depends on: not the targets, x0 or the bound values."""
    b = pb.bounds
    on = tuple(n for n in ("joint_min", "joint_max", *PATH_KINDS) if getattr(b, n) is not None)
    return repr((pb.vehicle.key, pb.actuation.layout, pb.actuation.n_joints, pb.weights,
                 pb.step, pb.stationary_final, hard_target, on, keep_out))


_STAGE_OCPS: BoundedCache[StageModel] = BoundedCache(16)


def _stage_ocp(key: str, pb: Problem, hard_target: bool,
               keep_out: tuple[KeepOut, ...] = ()) -> StageModel:
    """One StageModel per structure key (targets, x0 and bound values are parameters)."""
    return _STAGE_OCPS.get_or_build(key, lambda: _build_stage_ocp(pb, hard_target, keep_out))


def _build_stage_ocp(pb: Problem, hard_target: bool,
                     keep_out: tuple[KeepOut, ...] = ()) -> StageModel:
    veh, act = pb.vehicle, pb.actuation
    NX, NU, NQ = veh.nx, act.nu, veh.nq
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    nb = bound_values(pb).size
    # p = (dt, P_k, u_min, u_max, bounds); pN = (P_N, bounds)
    p, pN = ca.SX.sym("p", 1 + costs.NP + 2 * NU + nb), ca.SX.sym("pN", costs.NP + nb)
    lb, ub = p[1 + costs.NP:1 + costs.NP + NU], p[1 + costs.NP + NU:1 + costs.NP + 2 * NU]
    srows, snames = _state_rows(pb, x, p[1 + costs.NP + 2 * NU:])
    trows, _ = _state_rows(pb, x, pN[costs.NP:])
    krows, knames = _keep_out_rows(pb, x, keep_out)
    srows, snames, trows = srows + krows, snames + knames, trows + krows
    thrusters = range(1, act.n_thrusters + 1)
    joints = range(1, act.n_joints + 1)
    u_names = ([f"thrust_max[{j}]" for j in thrusters] + [f"torque_max[{i}]" for i in joints]
               + [f"thrust_min[{j}]" for j in thrusters] + [f"torque_min[{i}]" for i in joints])
    c_path = ca.vertcat(u - ub, lb - u, *srows)
    c_term = ca.vertcat(*trows) if trows else None
    eq, eq_names = [], []
    if pb.stationary_final:
        eq.append(x[NQ:])
        eq_names += [f"stationary v_N[{i}]" for i in range(NX - NQ)]
    if hard_target:
        eq.append(veh.ee_position(x[:NQ]) - pN[0:3])
        eq_names += [f"hard_target {a}" for a in "xyz"]
    fn = ca.Function
    return costs.stage_model(
        pb, 2 * NU + nb, nb,
        path_ineq=fn("c", [x, u, p], [c_path]),
        terminal_ineq=None if c_term is None else fn("cN", [x, pN], [c_term]),
        terminal_eq=fn("eN", [x, pN], [ca.vertcat(*eq)]) if eq else None,
        path_ineq_names=tuple(u_names + snames), terminal_ineq_names=tuple(snames),
        terminal_eq_names=tuple(eq_names))


def stage_ocp(pb: Problem, hard_target: bool = False,
              keep_out: tuple[KeepOut, ...] = ()) -> StageModel:
    """The :class:`ocp.stage.StageModel` of ``pb`` (cached by structure: targets are parameters)."""
    keep_out = tuple(keep_out)
    return _stage_ocp(_structure_key(pb, hard_target, keep_out), pb, hard_target, keep_out)


def parameters(pb: Problem, hard_target: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(P (N, n_p) stage parameters (dt, P_k, u_min, u_max, bounds), P_N (P_N, bounds))."""
    Pk = costs.knot_parameters(pb)
    lb, ub = control_bounds(pb)
    beta = bound_values(pb)
    N = pb.knots
    P = np.hstack([np.full((N, 1), pb.dt), Pk[:-1], np.tile(lb, (N, 1)), np.tile(ub, (N, 1)),
                   np.tile(beta, (N, 1))])
    PN = np.r_[Pk[-1], beta]
    if hard_target:
        PN[3] = 0.0          # the final position target is a constraint, not a cost
    return P, PN


def _check(pb: Problem) -> None:
    if pb.free_time:
        raise OcpError("the csolver solver needs a fixed final time (use --solver ipopt)")
    g0 = [float(g) for g in path_constraints(pb, ca.DM(np.asarray(pb.x0)))]
    if any(g < -1e-9 for g in g0):
        raise OcpError("the initial state violates a path bound (tilt or floor heights) by "
                       f"{-min(g0):.3g}")


def supports(pb: Problem) -> bool:
    """csolver solves every fixed-time problem (any vehicle, any bounds; multiple
    shooting).  A free final time goes to IPOPT."""
    return not pb.free_time


def hover_guess(pb: Problem) -> tuple[np.ndarray, np.ndarray]:
    """Every knot at x0, hover thrusts clipped to the box (gaps where they do not hover:
    the forward pass closes them by (1 - alpha) per step instead of rolling a falling,
    spinning vehicle out over the whole horizon)."""
    U = np.tile(np.clip(hover(pb.vehicle, pb.actuation), *control_bounds(pb)), (pb.knots, 1))
    return np.tile(np.asarray(pb.x0, dtype=float), (pb.knots + 1, 1)), U


def solve_csolver(pb: Problem, warm: Solution | None = None, max_iter: int = 200,
                  hard_target: bool = False, compile_c: bool | str = True, guess=None,
                  method: str = "shooting", keep_out: tuple[KeepOut, ...] = (),
                  **options) -> Solution:
    """Solve ``pb`` with the constrained Riccati interior point of :mod:`ocp.csolver.core`.

    ``guess=(X, U)`` overrides the warm start (hover, or ``warm``'s X, U).
    ``extra['kkt']`` holds the certificate, ``extra['active_constraints']`` the multipliers.
    """
    if method != "shooting":
        raise OcpError(f"the csolver solver uses multiple shooting, not '{method}' "
                       "(use --solver ipopt for collocation)")
    _check(pb)
    x0 = np.asarray(pb.x0, dtype=float)
    for ko in keep_out:
        p0 = np.array(_frame_position(pb, ca.DM(x0), ko.frame)).ravel()
        if np.linalg.norm(p0 - np.asarray(ko.center)) < ko.radius:
            raise OcpError(f"the initial {ko.frame} position lies inside the keep-out sphere "
                           f"(center {ko.center}, radius {ko.radius} m)")
    ocp = stage_ocp(pb, hard_target, keep_out)
    if guess is not None:
        X, U = (np.asarray(a, dtype=float) for a in guess)
    elif warm is not None and warm.problem.knots == pb.knots:
        X, U = warm.X, warm.U
    else:
        X, U = hover_guess(pb)
    P, PN = parameters(pb, hard_target)
    res = core.solve(ocp, np.asarray(pb.x0), X, U, P, PN, max_iter=max_iter,
                     compile_c=compile_c, **options)
    extra = {"transcription": "shooting", "kkt": res.kkt.as_dict(),
             "active_constraints": res.active_multipliers(ocp),
             "cost_history": [h[0] for h in res.history]}
    if not res.success:
        extra["worst_violation"] = res.kkt.worst
    return Solution(problem=pb, X=res.X, U=res.U, horizon=pb.horizon, solver=SOLVER_NAME,
                    status=res.status, success=res.success, iterations=res.iterations,
                    solve_time_s=res.solve_time_s, extra=extra)
