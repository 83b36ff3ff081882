"""The optimal control problems: convergence, bounds checked on the solution, replay through
the Pinocchio plant, agreement between solvers, clear errors for bad targets."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from ocp import EndEffectorTarget, OcpError, canonical, demining, solve
from ocp.canonical import CANONICAL_TARGET
from ocp.model import NQ, thrust_map
from ocp.results import bound_report
from ocp.run import optimize
from qm_pin.model.params import TABLE_II


def _ee_positions(robot, X):
    data = robot.model.createData()
    fid = robot.model.getFrameId("ee")
    out = []
    for x in X:
        pin.framesForwardKinematics(robot.model, data, x[:NQ])
        out.append(data.oMf[fid].translation.copy())
    return np.array(out)


def _replay_euler(robot, x0, U, dt):
    """Open-loop replay of U through pin.aba + pin.integrate (semi-implicit Euler)."""
    data = robot.model.createData()
    q, v = x0[:NQ].copy(), x0[NQ:].copy()
    X = [np.r_[q, v]]
    for u in U:
        a = pin.aba(robot.model, data, q, v, thrust_map(TABLE_II) @ u)
        v = v + a * dt
        q = pin.integrate(robot.model, q, v * dt)
        X.append(np.r_[q, v])
    return np.array(X)


@pytest.fixture(scope="module")
def canonical_solution():
    """The canonical problem (N = 50) solved once by the fast solver."""
    return solve(canonical(), "gn")


def test_canonical_problem_meets_its_target(canonical_solution, robot):
    sol = canonical_solution
    assert sol.success, sol.status
    p_ee = _ee_positions(robot, sol.X)    # measured with Pinocchio, not the OCP's kinematics
    assert np.linalg.norm(p_ee[-1] - np.array(CANONICAL_TARGET)) < 1e-3
    assert np.allclose(p_ee, sol.ee_position(), atol=1e-12)
    assert sol.max_defect() < 1e-9


def test_canonical_solution_respects_every_bound(canonical_solution):
    U, b = canonical_solution.U, canonical_solution.problem.bounds
    assert U[:, :4].min() >= b.thrust_min - 1e-9
    assert U[:, :4].max() <= b.thrust_max + 1e-9
    assert np.abs(U[:, 4:]).max() <= b.torque_max + 1e-9
    viol, active = bound_report(canonical_solution.problem, canonical_solution.X, U)
    assert viol == 0.0 and active == []        # the canonical optimum touches no bound


def test_optimal_controls_replayed_in_pinocchio_reproduce_the_states(canonical_solution,
                                                                     robot):
    sol = canonical_solution
    X = _replay_euler(robot, sol.X[0], sol.U, sol.problem.dt)
    assert np.abs(X - sol.X).max() < 1e-8


def test_fast_solver_and_ipopt_find_the_same_optimum():
    pb = canonical(knots=10)
    a, b = solve(pb, "gn"), solve(pb, "ipopt")
    assert a.success and b.success
    assert abs(a.cost() - b.cost()) <= 1e-6 * b.cost()
    assert np.abs(a.U - b.U).max() < 1e-4


def test_warm_start_from_previous_solution_converges_at_once():
    pb = canonical(knots=10)
    first = solve(pb, "gn")
    again = solve(pb, "gn", warm=first)
    assert again.success and again.iterations <= 2
    assert abs(again.cost() - first.cost()) <= 1e-9 * first.cost()


def test_demining_bounds_hold_and_are_active(robot):
    pb = demining(knots=15)
    sol = solve(pb, "ipopt")
    assert sol.success, sol.status
    b = pb.bounds
    U, X = sol.U, sol.X
    assert U[:, :4].min() >= b.thrust_min - 1e-7 and U[:, :4].max() <= b.thrust_max + 1e-7
    assert X[:, 2].min() >= b.body_floor - 1e-7
    p_ee = _ee_positions(robot, X)
    assert p_ee[:, 2].min() >= b.ee_floor - 1e-7
    tilt = np.arccos(np.clip(1 - 2 * (X[:, 3] ** 2 + X[:, 4] ** 2), -1, 1))
    assert tilt.max() <= b.tilt_max + 1e-7
    assert np.linalg.norm(p_ee[-1] - np.array(pb.targets[-1].position)) < 1e-3
    _, active = bound_report(pb, X, U)
    assert len(active) >= 2


def test_rk4_solution_replays_in_a_fine_pinocchio_integration(robot):
    """RK4 shooting matches the continuous plant: fine pin.aba integration, ZOH controls."""
    pb = canonical(knots=20, step="rk4")
    sol = solve(pb, "ipopt")
    assert sol.success
    substeps = 100
    X = _replay_euler(robot, sol.X[0], np.repeat(sol.U, substeps, axis=0), pb.dt / substeps)
    p_fine = _ee_positions(robot, X[::substeps])
    assert np.abs(p_fine - sol.ee_position()).max() < 1e-3


def test_collocation_orientation_and_via_point():
    R = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0))   # EE axis x along -Z
    targets = (EndEffectorTarget((0.2, 0.0, 0.1), time=0.5),
               EndEffectorTarget((0.3, 0.1, 0.2), orientation=R))
    pb = canonical(knots=8, horizon=1.0).with_(targets=targets)
    sol = solve(pb, "ipopt", method="collocation")
    assert sol.success
    errs = sol.ee_errors()
    assert max(errs) < 5e-3


def test_free_final_time_shortens_an_easy_motion():
    pb = canonical(knots=10, target=(0.1, 0.0, -0.2)).with_(free_time=True)
    sol = solve(pb, "ipopt")
    assert sol.success
    assert 0.2 <= sol.horizon < 2.0


def test_nan_target_is_refused():
    with pytest.raises(OcpError, match="finite"):
        canonical(target=(math.nan, 0.0, 0.0))


def test_target_outside_the_workspace_is_refused():
    """The bound of problem._check_reach is tight for straight up: with every thrust at its
    cap the end effector rises (F / m - g) t^2 / 2, and a target just beyond that plus twice
    the vehicle's size is refused, one just within it accepted."""
    from ocp.vehicles import vehicle_named

    veh, act = vehicle_named("paper")
    m, r_body, r_ee = veh.extent()
    assert m == pytest.approx(0.606) and 0 < r_ee < 1 and 0 < r_body < 1
    F, g, T = 4 * 3.69964434, 5.94486 / m, 2.0
    rise = 0.5 * (F / m - g) * T ** 2 + 2 * (r_body + r_ee)
    x0, y0, z0 = np.array(veh.ee_position(np.asarray(veh.q0))).ravel()
    canonical(target=(x0, y0, z0 + rise - 1e-6))
    with pytest.raises(OcpError, match="outside the workspace"):
        canonical(target=(x0, y0, z0 + rise + 1e-6))


def test_target_below_the_floor_is_refused():
    with pytest.raises(OcpError, match="below the floor"):
        demining(target=(0.5, 0.0, -2.0))


def test_unreachable_target_reports_status_and_keeps_results(tmp_path):
    pb = canonical(knots=10, target=(40.0, 0.0, 0.0))   # inside the workspace bound
    with pytest.raises(OcpError) as info:
        optimize(pb, "gn", tmp_path, html=False)
    msg = str(info.value)
    assert "target not reached" in msg and "status" in msg and "error" in msg
    # the best-found motion under the partial names (docs/reliability.md, "Outputs")
    assert (tmp_path / "trajectory.partial.npz").exists()
    assert (tmp_path / "summary.partial.json").exists()
    assert not (tmp_path / "trajectory.npz").exists()


def test_thrust_limits_too_tight_to_hover_are_reported(tmp_path):
    from dataclasses import replace

    pb = canonical(knots=10)
    pb = pb.with_(bounds=replace(pb.bounds, thrust_max=1.2))   # 4 x 1.2 N < m g
    with pytest.raises(OcpError, match="target not reached"):
        optimize(pb, "ipopt", tmp_path, html=False, max_iter=100)


def test_gn_certificate_is_its_stopping_rule_and_evaluates_any_point(canonical_solution):
    """ocp.gauss_newton.certificate gives, at the returned point, the residuals that
    stopped the solver; at hover (the start) it is far from passing; 'tol' is refused."""
    from ocp.gauss_newton import certificate, solve_gn

    sol = canonical_solution
    kkt, J = certificate(sol.problem, sol.X, sol.U)
    assert kkt.ok() and J == pytest.approx(sol.cost(), rel=1e-12)
    assert kkt.stationarity == pytest.approx(sol.extra["kkt"]["stationarity"], rel=1e-9)
    X0 = np.tile(np.asarray(sol.problem.x0), (sol.problem.knots + 1, 1))
    U0 = np.tile(sol.U.mean(axis=0), (sol.problem.knots, 1))
    assert certificate(sol.problem, X0, U0)[0].stationarity > 1.0
    with pytest.raises(TypeError, match="one stopping rule"):
        solve_gn(sol.problem, tol=1e-9)
