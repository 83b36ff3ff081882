"""The benchmark problems in Crocoddyl (runs in its own venv: setup_crocoddyl_env.sh).

Never imported by qm-pin: bench_ocp.py starts this file as a subprocess in the Crocoddyl
environment and talks to it by JSON lines on stdin/stdout:

    {"cmd": "check", "x": [[17]...], "u": [[6]...]}          -> {"a": [[8]...], "versions": ...}
    {"cmd": "solve", "problem": {...}, "maxiter": k, "repeats": r, "warmup": w,
     "record": bool, "iterates": bool}
        -> {"times_s": [...], "iterations": n, "cost": J, "costs": [J_1..J_n],
            "iterates": [{"X", "U"} after iteration 1..n] (record and iterates only),
            "ee_final_error_m": e, "X": ..., "U": ...}
    {"cmd": "quit"}

The model is built from the committed urdf/qm_pin.urdf on a free-flyer root.  Actuation:
ActuationModelFloatingBaseThrusters with the problem's thrusters (bench_ocp.rotor_config of
the problem's layout: for the paper qm_pin.model.thrusters.paper_layout, the "+" rotors; drag
torque coefficient c_m / c_f = Kd / b, spin direction from the yaw sign), which also passes
the joint torques through.  Costs (Crocoddyl's quadratic
activation is 0.5 ||r||^2_W, so every weight is doubled to give the README's J):

    running:  dt (||F - F_h||^2 + 10 ||tau - tau_h||^2 + 0.01 ||v||^2)
    terminal: 1e4 ||p_ee - p*||^2 + 100 ||v_N||^2

IntegratedActionModelEuler (semi-implicit: v+ = v + a dt, q+ = q (+) v+ dt), SolverBoxFDDP
warm-started at hover, control box from the problem.

``problem["solver"] = "csqp"`` (benchmarks/bench_csolver.py): mim-solvers' SolverCSQP (merit
line search) with the constraints of ``problem["constraints"]`` as Crocoddyl
ConstraintModelManager residuals: the control box (ResidualModelControl), the end-effector
and body floors (ResidualModelFrameTranslation of ``ee`` and ``base``, lower bound on z) and
the tilt limit (R_IB[2, 2] >= cos(tilt_max): a small Python residual, ``TiltResidual``,
as Crocoddyl has no such residual in C++), on every running node (x_k, u_k) and the state
ones on the terminal node.  mim-solvers is imported only then (it needs LD_LIBRARY_PATH to
its venv's cmeel.prefix/lib).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import crocoddyl
import numpy as np
import pinocchio as pin

URDF = Path(__file__).resolve().parents[1] / "urdf" / "qm_pin.urdf"


_MODELS: dict[str, pin.Model] = {}


def build_model(cfg: dict | None = None) -> pin.Model:
    """The problem's URDF (cfg["urdf"], default the committed urdf/qm_pin.urdf), free flyer."""
    path = str((cfg or {}).get("urdf") or URDF)
    if path not in _MODELS:
        _MODELS[path] = pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())
    return _MODELS[path]


def actuation(state, cfg: dict):
    """Four thrusters (+ layout) and the two joint torques, as in ocp.model.thrust_map."""
    thrusters = []
    n = len(cfg["rotor_positions"])
    f_lo = np.broadcast_to(np.asarray(cfg["thrust_min"], dtype=float), (n,))
    f_hi = np.broadcast_to(np.asarray(cfg["thrust_max"], dtype=float), (n,))
    for pos, yaw_sign, lo, hi in zip(cfg["rotor_positions"], cfg["yaw_signs"], f_lo, f_hi,
                                     strict=True):
        M = pin.SE3(np.eye(3), np.asarray(pos, dtype=float))
        # Crocoddyl 3.2.1: a CW thruster gives +ctorque * F about z_B, a CCW one -ctorque * F
        # (checked by bench_ocp.check_models against ocp.model.thrust_map).
        kind = crocoddyl.ThrusterType.CW if yaw_sign > 0 else crocoddyl.ThrusterType.CCW
        thrusters.append(crocoddyl.Thruster(M, cfg["ctorque"], kind, float(lo), float(hi)))
    return crocoddyl.ActuationModelFloatingBaseThrusters(state, thrusters)


class TiltResidual(crocoddyl.ResidualModelAbstract):
    """r = R_IB[2, 2] = 1 - 2 (qx^2 + qy^2): the cosine of the tilt (z_B against Z)."""

    def __init__(self, state, nu: int) -> None:
        crocoddyl.ResidualModelAbstract.__init__(self, state, 1, nu, True, False, False)

    def calc(self, data, x, u=None):
        qx, qy = x[3], x[4]
        data.r[0] = 1.0 - 2.0 * (qx * qx + qy * qy)

    def calcDiff(self, data, x, u=None):
        # R (+) w = R exp(w): d R[2,2] = w . (e_z x R^T e_z)  (w in the tangent at x)
        R_IB = pin.Quaternion(np.asarray(x[3:7])).toRotationMatrix()
        zb = R_IB[2, :]                     # R^T e_z
        Rx = data.Rx                        # a 1 x ndx row (numpy shows it 1-D)
        Rx[:] = 0.0
        row = np.cross([0.0, 0.0, 1.0], zb)
        if Rx.ndim == 1:
            Rx[3:6] = row
        else:
            Rx[0, 3:6] = row


def constraint_manager(state, model: pin.Model, nu: int, cfg: dict, terminal: bool):
    """ConstraintModelManager of one node (see the module docstring)."""
    cons = cfg.get("constraints") or {}
    mgr = crocoddyl.ConstraintModelManager(state, nu)
    inf = np.inf
    if not terminal:
        n_f = len(cfg["rotor_positions"])
        n_j = nu - n_f

        def per(key: str, n: int) -> np.ndarray:       # one value or one per entry
            return np.broadcast_to(np.asarray(cfg[key], dtype=float), (n,))

        lb = np.r_[per("thrust_min", n_f), -per("torque_max", n_j)]
        ub = np.r_[per("thrust_max", n_f), per("torque_max", n_j)]
        mgr.addConstraint("u_box", crocoddyl.ConstraintModelResidual(
            state, crocoddyl.ResidualModelControl(state, nu), lb, ub))
    for name, frame in (("ee_floor", "ee"), ("body_floor", "base")):
        if cons.get(name) is not None:
            res = crocoddyl.ResidualModelFrameTranslation(state, model.getFrameId(frame),
                                                         np.zeros(3), nu)
            mgr.addConstraint(name, crocoddyl.ConstraintModelResidual(
                state, res, np.array([-inf, -inf, cons[name]]), np.array([inf, inf, inf])))
    if cons.get("tilt_max") is not None:
        mgr.addConstraint("tilt_max", crocoddyl.ConstraintModelResidual(
            state, TiltResidual(state, nu), np.array([np.cos(cons["tilt_max"])]),
            np.array([inf])))
    return mgr


def differential_models(model: pin.Model, cfg: dict):
    """(running, terminal) DifferentialActionModelFreeFwdDynamics of the problem."""
    state = crocoddyl.StateMultibody(model)
    act = actuation(state, cfg)
    nu = act.nu
    x_ref = np.asarray(cfg["x0"], dtype=float)
    u_ref = np.asarray(cfg["u_hover"], dtype=float)
    w = cfg["weights"]
    ee = model.getFrameId(cfg.get("ee_frame", "ee"))
    run, term = crocoddyl.CostModelSum(state, nu), crocoddyl.CostModelSum(state, nu)
    n_f, n_j = len(cfg["rotor_positions"]), nu - len(cfg["rotor_positions"])
    wu = 2.0 * np.r_[[w["thrust"]] * n_f, [w["torque"]] * n_j]
    run.addCost("u", crocoddyl.CostModelResidual(
        state, crocoddyl.ActivationModelWeightedQuad(wu),
        crocoddyl.ResidualModelControl(state, u_ref)), 1.0)
    wv = 2.0 * np.r_[np.zeros(state.nv), [w["velocity"]] * state.nv]
    run.addCost("v", crocoddyl.CostModelResidual(
        state, crocoddyl.ActivationModelWeightedQuad(wv),
        crocoddyl.ResidualModelState(state, x_ref, nu)), 1.0)
    term.addCost("ee", crocoddyl.CostModelResidual(
        state, crocoddyl.ResidualModelFrameTranslation(state, ee, np.asarray(cfg["target"]),
                                                       nu)), 2.0 * cfg["weight_position"])
    wvN = 2.0 * np.r_[np.zeros(state.nv), [w["final_velocity"]] * state.nv]
    term.addCost("vN", crocoddyl.CostModelResidual(
        state, crocoddyl.ActivationModelWeightedQuad(wvN),
        crocoddyl.ResidualModelState(state, x_ref, nu)), 1.0)
    dams = []
    for costs in (run, term):
        if cfg.get("solver") == "csqp":
            mgr = constraint_manager(state, model, nu, cfg, terminal=costs is term)
            dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, costs, mgr)
        else:
            dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, costs)

        def per(key: str, n: int) -> np.ndarray:
            return np.broadcast_to(np.asarray(cfg[key], dtype=float), (n,))

        lb = np.r_[per("thrust_min", n_f), -per("torque_max", n_j)]
        ub = np.r_[per("thrust_max", n_f), per("torque_max", n_j)]
        dam.u_lb, dam.u_ub = lb, ub
        dams.append(dam)
    return dams


def shooting_problem(model: pin.Model, cfg: dict) -> crocoddyl.ShootingProblem:
    dam_run, dam_term = differential_models(model, cfg)
    N, dt = cfg["knots"], cfg["horizon"] / cfg["knots"]
    running = crocoddyl.IntegratedActionModelEuler(dam_run, dt)
    terminal = crocoddyl.IntegratedActionModelEuler(dam_term, 0.0)
    problem = crocoddyl.ShootingProblem(np.asarray(cfg["x0"], dtype=float), [running] * N,
                                        terminal)
    # One thread, like ours: the wheel's default of 2 OpenMP threads spins for a core that a
    # loaded 2-core machine does not have (measured 10-20x slower solves).
    problem.nthreads = int(cfg.get("threads", 1))
    return problem


def check(model: pin.Model, cfg: dict, xs: list, us: list) -> dict:
    """Accelerations a(x, u) of the running differential model (for the model check)."""
    dam, _ = differential_models(model, cfg)
    data = dam.createData()
    acc = []
    for x, u in zip(xs, us, strict=True):
        dam.calc(data, np.asarray(x, dtype=float), np.asarray(u, dtype=float))
        acc.append(np.array(data.xout).tolist())
    return {"a": acc, "versions": {"crocoddyl": crocoddyl.__version__,
                                   "pinocchio": pin.__version__}}


class _Costs(crocoddyl.CallbackAbstract):
    """Records the cost (and, if asked, the iterate X, U) after every iteration (probing
    runs only, not timed)."""

    def __init__(self, iterates: bool = False) -> None:
        crocoddyl.CallbackAbstract.__init__(self)
        self.costs: list[float] = []
        self.iterates: list[dict] | None = [] if iterates else None

    def __call__(self, solver) -> None:
        self.costs.append(float(solver.cost))
        if self.iterates is not None:
            self.iterates.append({"X": np.array(solver.xs).tolist(),
                                  "U": np.array(solver.us).tolist()})


def solve(model: pin.Model, cfg: dict, maxiter: int, repeats: int, warmup: int,
          record: bool, iterates: bool = False) -> dict:
    problem = shooting_problem(model, cfg)
    if cfg.get("solver") == "csqp":
        import mim_solvers

        solver = mim_solvers.SolverCSQP(problem)
        solver.use_filter_line_search = False
        solver.termination_tolerance = cfg.get("termination_tolerance", 1e-6)
        solver.max_qp_iters = int(cfg.get("max_qp_iters", 1000))
        solver.eps_abs = cfg.get("eps_abs", 1e-6)
        solver.eps_rel = cfg.get("eps_rel", 0.0)
        solver.with_callbacks = False
    else:
        solver = crocoddyl.SolverBoxFDDP(problem)
        solver.th_stop = cfg.get("th_stop", 1e-12)
    N = cfg["knots"]
    xs0 = [np.asarray(cfg["x0"], dtype=float)] * (N + 1)
    us0 = [np.asarray(cfg["u_hover"], dtype=float)] * N
    rec = None
    if record:
        rec = _Costs(iterates)
        solver.setCallbacks([rec])
        solver.solve(xs0, us0, maxiter, False)
        solver.setCallbacks([])
    times = []
    for i in range(warmup + repeats):
        t0 = time.perf_counter()
        solver.solve(xs0, us0, maxiter, False)
        dt = time.perf_counter() - t0
        if i >= warmup:
            times.append(dt)
    data = model.createData()
    xN = np.array(solver.xs[-1])
    pin.framesForwardKinematics(model, data, xN[:model.nq])
    p_ee = data.oMf[model.getFrameId(cfg.get("ee_frame", "ee"))].translation
    extra = {}
    if cfg.get("solver") == "csqp":
        extra = {"kkt": float(solver.KKT), "qp_iters": int(solver.qp_iters),
                 "constraint_norm": float(solver.constraint_norm),
                 "gap_norm": float(solver.gap_norm)}
    return {**extra, "times_s": times, "iterations": int(solver.iter),
            "cost": float(solver.cost),
            "costs": rec.costs if rec else [],
            **({"iterates": rec.iterates} if rec and rec.iterates is not None else {}),
            "ee_final_error_m": float(np.linalg.norm(p_ee - np.asarray(cfg["target"]))),
            "X": np.array(solver.xs).tolist(), "U": np.array(solver.us).tolist()}


def main() -> int:
    for line in sys.stdin:
        msg = json.loads(line)
        if msg["cmd"] == "quit":
            break
        model = build_model(msg["problem"])
        if msg["cmd"] == "check":
            out = check(model, msg["problem"], msg["x"], msg["u"])
        else:
            out = solve(model, msg["problem"], int(msg["maxiter"]), int(msg.get("repeats", 1)),
                        int(msg.get("warmup", 0)), bool(msg.get("record", False)),
                        bool(msg.get("iterates", False)))
        sys.stdout.write(json.dumps(out) + "\n")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
