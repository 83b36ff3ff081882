"""The constrained Riccati interior point (ocp.csolver): certificate, IPOPT's optimum, replay.

Run on the CasADi virtual machine (compile_c=False) with short horizons to stay fast.
"""

import dataclasses

import numpy as np
import pytest

from ocp import canonical, demining, solve
from ocp.csolver import (TOL_COMPLEMENTARITY, TOL_FEASIBILITY, TOL_STATIONARITY,
                         CsolverError, solve_csolver)
from ocp.csolver.adapter import control_bounds
from ocp.model import step_function
from ocp.results import bound_report


def _replay(pb, U):
    """Roll the returned controls out from x0 through the step (not the solver's iterates)."""
    F = step_function(pb.params, pb.step)
    X = [np.asarray(pb.x0, dtype=float)]
    for u in U:
        X.append(np.array(F(X[-1], u, pb.dt)).ravel())
    return np.array(X)


def _certified(sol):
    k = sol.extra["kkt"]
    return (k["stationarity"] <= TOL_STATIONARITY and k["primal_feasibility"] <= TOL_FEASIBILITY
            and k["complementarity"] <= TOL_COMPLEMENTARITY)


def test_canonical_from_hover_matches_ipopt():
    pb = canonical(knots=20)
    sol = solve_csolver(pb, compile_c=False, max_iter=150)
    assert sol.success and sol.status == "converged" and _certified(sol)
    ref = solve(pb, "ipopt")
    # measured: equal to 5e-15 relative
    assert abs(sol.cost() - ref.cost()) <= 1e-9 * ref.cost()


def test_demining_active_thrust_cap_matches_ipopt_and_replays():
    pb = demining(knots=20)
    ref = solve(pb, "ipopt")
    sol = solve_csolver(pb, warm=ref, compile_c=False, max_iter=250, mu0=1e-4,
                        hessian="lagrangian")
    assert sol.success and _certified(sol)
    # measured 2e-7 relative (IPOPT stops at its own tol = 1e-8)
    assert abs(sol.cost() - ref.cost()) <= 1e-6 * ref.cost()
    assert "thrust_max[3]" in sol.extra["active_constraints"]
    lb, ub = control_bounds(pb)
    assert np.all(sol.U >= lb - 1e-9) and np.all(sol.U <= ub + 1e-9)
    X = _replay(pb, sol.U)
    assert np.abs(X - sol.X).max() < 1e-8
    viol, _ = bound_report(pb, X, sol.U)
    assert viol <= 1e-8


def test_thrust_that_cannot_hover_names_the_violated_constraint():
    pb = demining(knots=20)
    pb = pb.with_(bounds=dataclasses.replace(pb.bounds, thrust_min=0.5, thrust_max=1.2))
    sol = solve_csolver(pb, compile_c=False, max_iter=40)
    assert not sol.success
    assert "body_floor" in sol.extra["worst_violation"]
    assert "violated by" in sol.extra["worst_violation"]


def test_bad_hessian_option_is_refused():
    with pytest.raises(CsolverError, match="hessian"):
        solve_csolver(canonical(knots=5), compile_c=False, hessian="newton")
