"""The constrained Riccati interior point (ocp.csolver): certificate, IPOPT's optimum, replay
on the Pinocchio plant, infeasible problems.

Run on the CasADi virtual machine (compile_c=False) with short horizons to stay fast.
"""

import dataclasses
import math

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from ocp import canonical, demining, solve
from ocp.csolver import (TOL_COMPLEMENTARITY, TOL_FEASIBILITY, TOL_STATIONARITY,
                         CsolverError, solve_csolver)
from ocp.csolver.adapter import control_bounds
from ocp.model import NQ, thrust_map
from qm_pin.model.robot import load_robot


def _certified(sol):
    k = sol.extra["kkt"]
    return (k["stationarity"] <= TOL_STATIONARITY and k["primal_feasibility"] <= TOL_FEASIBILITY
            and k["complementarity"] <= TOL_COMPLEMENTARITY)


def _replay_pinocchio(pb, U):
    """Semi-implicit Euler of the returned controls on the Pinocchio model of the URDF
    (pin.aba, pin.integrate): a plant independent of the solver's hand-derived model."""
    robot = load_robot(pb.params)
    model, data = robot.model, robot.data()
    S = thrust_map(pb.params)
    q, v = np.asarray(pb.x0[:NQ], dtype=float), np.asarray(pb.x0[NQ:], dtype=float)
    X = [np.r_[q, v]]
    for u in U:
        v = v + pin.aba(model, data, q, v, S @ u) * pb.dt
        q = pin.integrate(model, q, v * pb.dt)
        X.append(np.r_[q, v])
    ee = robot.frame_id("ee")
    z_ee = []
    for x in X:
        pin.framesForwardKinematics(model, data, x[:NQ])
        z_ee.append(data.oMf[ee].translation[2])
    return np.array(X), np.array(z_ee)


def test_difference_inverts_the_retraction():
    from ocp.vehicle import Vehicle

    veh = Vehicle.from_params()
    x, d = ca.SX.sym("x", 17), ca.SX.sym("d", 16)
    f = ca.Function("f", [x, d], [veh.state_difference(x, veh.retract(x, d))])
    rng = np.random.default_rng(3)
    for scale in (1e-9, 1e-3, 0.5):
        quat = rng.normal(size=4)
        x0 = np.r_[rng.normal(size=3), quat / np.linalg.norm(quat), rng.normal(size=10)]
        d0 = rng.normal(size=16) * scale
        assert np.abs(np.array(f(x0, d0)).ravel() - d0).max() < 1e-13


def test_canonical_from_hover_matches_ipopt():
    pb = canonical(knots=20)
    sol = solve_csolver(pb, compile_c=False)
    assert sol.success and sol.status == "converged" and _certified(sol)
    ref = solve(pb, "ipopt")
    assert abs(sol.cost() - ref.cost()) <= 1e-9 * ref.cost()   # measured 5e-15


def test_demining_from_hover_matches_ipopt_and_replays_on_pinocchio():
    pb = demining(knots=20)
    sol = solve_csolver(pb, compile_c=False)
    assert sol.success and _certified(sol)
    ref = solve(pb, "ipopt")
    assert abs(sol.cost() - ref.cost()) <= 1e-6 * ref.cost()
    assert "thrust_max[3]" in sol.extra["active_constraints"]
    lb, ub = control_bounds(pb)
    assert np.all(sol.U >= lb - 1e-9) and np.all(sol.U <= ub + 1e-9)
    X, z_ee = _replay_pinocchio(pb, sol.U)
    assert np.abs(X - sol.X).max() < 1e-7          # the two models agree along the motion
    b = pb.bounds
    assert z_ee.min() >= b.ee_floor - 1e-7
    assert X[:, 2].min() >= b.body_floor - 1e-7
    cos_tilt = 1 - 2 * (X[:, 3] ** 2 + X[:, 4] ** 2)
    assert cos_tilt.min() >= math.cos(b.tilt_max) - 1e-7


def test_thrust_that_cannot_hover_names_the_violated_constraint():
    pb = demining(knots=20)
    pb = pb.with_(bounds=dataclasses.replace(pb.bounds, thrust_min=0.5, thrust_max=1.2))
    sol = solve_csolver(pb, compile_c=False, max_iter=40)
    assert not sol.success
    why = sol.extra["worst_violation"]
    # the solver holds the floors and gives up the dynamics: the message says so
    assert why.startswith("dynamics (shooting gap) at knot") and "violated by" in why
    assert "no motion within the bounds meets the dynamics" in why


def test_bad_options_are_refused():
    with pytest.raises(CsolverError, match="hessian"):
        solve_csolver(canonical(knots=5), compile_c=False, hessian="newton")
    with pytest.raises(CsolverError, match="rollout"):
        solve_csolver(canonical(knots=5), compile_c=False, rollout="single")


def test_stationary_end_matches_ipopt():
    pb = demining(knots=20, stationary_final=True)
    sol = solve_csolver(pb, compile_c=False)
    assert sol.success and _certified(sol)
    assert np.abs(sol.X[-1, NQ:]).max() <= TOL_FEASIBILITY      # v_N = 0 (measured 1.6e-10)
    ref = solve(pb, "ipopt", tol=1e-10)
    assert abs(sol.cost() - ref.cost()) <= 1e-6 * ref.cost()    # measured 1.0e-8
    assert any(n.startswith("stationary") for n in sol.extra["active_constraints"])


def test_hard_target_is_reached_exactly():
    pb = canonical(knots=20)
    soft = solve_csolver(pb, compile_c=False)
    hard = solve_csolver(pb, compile_c=False, hard_target=True)
    assert hard.success and _certified(hard)
    assert hard.ee_errors()[-1] < 1e-9 < soft.ee_errors()[-1]  # measured 1.4e-12 vs 6e-6


def test_keep_out_sphere_on_the_end_effector_is_respected():
    from ocp.csolver.adapter import KeepOut

    pb = canonical(knots=20)
    free = solve_csolver(pb, compile_c=False)
    center = tuple(free.ee_position()[10])           # on the free optimum's path
    ko = KeepOut(center=center, radius=0.1)
    sol = solve_csolver(pb, compile_c=False, keep_out=(ko,))
    assert sol.success and _certified(sol)
    dist = np.linalg.norm(sol.ee_position() - np.asarray(center), axis=1)
    assert dist.min() >= 0.1 - 1e-8                  # held at every knot
    assert dist.min() <= 0.1 + 1e-6                  # and active
    assert "keep_out[0] (ee)" in sol.extra["active_constraints"]
    assert sol.cost() > free.cost()
    with pytest.raises(Exception, match="keep-out frame"):
        KeepOut(center=(0, 0, 0), radius=0.1, frame="arm")


def test_core_is_vehicle_agnostic_double_integrator_matches_ipopt():
    """The core on a model of its own (1-D double integrator, force box active)."""
    from ocp.csolver.core import solve as core_solve
    from ocp.stage import StageModel

    x, y, u, p = ca.SX.sym("x", 2), ca.SX.sym("y", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    dx, pN = ca.SX.sym("dx", 2), ca.SX.sym("pN", 1)
    dt, N, u_max = 0.1, 30, 0.6
    F = ca.vertcat(x[0] + dt * x[1] + 0.5 * dt * dt * u[0], x[1] + dt * u[0])
    ocp = StageModel(
        nx=2, ndx=2, nu=1,
        dynamics=ca.Function("F", [x, u, p], [F]),
        integrate=ca.Function("i", [x, dx], [x + dx]),
        difference=ca.Function("d", [x, y], [y - x]),
        running=ca.Function("r", [x, u, p], [ca.sqrt(dt) * u]),
        terminal=ca.Function("rN", [x, pN], [10.0 * ca.vertcat(x[0] - pN[0], x[1])]),
        path_ineq=ca.Function("c", [x, u, p], [ca.vertcat(u - u_max, -u - u_max)]),
        path_ineq_names=("u_max", "u_min"))
    x0 = np.zeros(2)
    res = core_solve(ocp, x0, np.zeros((N + 1, 2)), np.zeros((N, 1)), np.zeros((N, 1)),
                     np.array([1.0]), compile_c=False)
    assert res.success and res.kkt.ok()
    assert np.abs(res.U).max() <= u_max + 1e-9
    assert res.active_multipliers(ocp)["u_max"]["max_multiplier"] > 0
    # the same problem for IPOPT, written out directly
    U = ca.SX.sym("U", N)
    xk, J = ca.DM(x0), 0
    Fn = ca.Function("F", [x, u], [F])
    for k in range(N):
        J += dt * U[k] ** 2
        xk = Fn(xk, U[k])
    J += 100.0 * ((xk[0] - 1.0) ** 2 + xk[1] ** 2)
    nlp = ca.nlpsol("s", "ipopt", {"x": U, "f": J},
                    {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes",
                                                    "tol": 1e-12}})
    ref = nlp(x0=np.zeros(N), lbx=-u_max, ubx=u_max)
    J_ref = float(ref["f"])
    assert abs(res.cost - J_ref) <= 1e-7 * J_ref


def test_joint_limits_active_match_ipopt():
    pb = canonical(knots=20)
    free = solve_csolver(pb, compile_c=False)
    # half the free optimum's joint excursions: every limit binds (measured)
    jmin, jmax = 0.5 * free.X[:, 7:9].min(axis=0), 0.5 * free.X[:, 7:9].max(axis=0)
    pb = pb.with_(bounds=dataclasses.replace(pb.bounds, joint_min=tuple(jmin),
                                             joint_max=tuple(jmax)))
    sol = solve_csolver(pb, compile_c=False)
    assert sol.success and _certified(sol)
    assert np.all(sol.X[:, 7:9] >= jmin - 1e-9) and np.all(sol.X[:, 7:9] <= jmax + 1e-9)
    assert {"joint_max[1]", "joint_max[2]", "joint_min[1]", "joint_min[2]"} <= set(
        sol.extra["active_constraints"])
    ref = solve(pb, "ipopt", tol=1e-10)
    assert abs(sol.cost() - ref.cost()) <= 1e-6 * ref.cost()    # measured 6.3e-8


def test_from_a_scattered_guess_reaches_ipopts_optimum():
    """Globalisation from a poor guess: controls anywhere in the box, knots scattered."""
    pb = demining(knots=20)
    lb, ub = control_bounds(pb)
    rng = np.random.default_rng(5)
    U = rng.uniform(lb, ub, size=(pb.knots, 6))
    X = np.tile(np.asarray(pb.x0), (pb.knots + 1, 1))
    X[1:, 0:3] += rng.normal(scale=0.3, size=(pb.knots, 3))
    X[1:, 9:] += rng.normal(scale=0.5, size=(pb.knots, 8))
    sol = solve_csolver(pb, guess=(X, U), compile_c=False, max_iter=300)
    assert sol.success and _certified(sol)
    ref = solve(pb, "ipopt", tol=1e-10)
    assert abs(sol.cost() - ref.cost()) <= 1e-6 * ref.cost()


def test_per_thruster_bounds_match_ipopt():
    """A tuple of thrust limits (one per thruster): only rotor 3's cap binds."""
    pb = canonical(knots=20)
    cap = (3.7, 3.7, 1.6, 3.7)          # rotor 3 hovers at 1.663 N
    pb = pb.with_(bounds=dataclasses.replace(pb.bounds, thrust_max=cap))
    sol = solve_csolver(pb, compile_c=False)
    assert sol.success and _certified(sol)
    assert np.all(sol.U[:, :4] <= np.asarray(cap) + 1e-9)
    active = sol.extra["active_constraints"]
    assert "thrust_max[3]" in active and "thrust_max[1]" not in active
    ref = solve(pb, "ipopt", tol=1e-10)
    assert abs(sol.cost() - ref.cost()) <= 1e-6 * ref.cost()
