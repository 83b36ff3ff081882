"""The stage layer (ocp.stage): one step, its LQ data, the Lagrangian Hessian, the cache, and
gn's Newton finish on it."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ocp import canonical, costs
from ocp.gauss_newton import _model, solve_gn
from ocp.memo import BoundedCache, forget_all
from ocp.model import hover
from ocp.stage import lq_function, step_function, terminal_lq_function

PB = canonical(knots=10)
VEH, ACT = PB.vehicle, PB.actuation
NDX, NU = VEH.ndx, ACT.nu
_xs, _dxs = ca.SX.sym("x", VEH.nx), ca.SX.sym("dx", NDX)
_RETRACT = ca.Function("retract", [_xs, _dxs], [VEH.retract(_xs, _dxs)])


def _retract(x, dx) -> np.ndarray:
    return np.array(_RETRACT(x, dx)).ravel()


def _point(seed: int):
    """A seeded state near hover, a control near hover, the next knot and its parameters."""
    rng = np.random.default_rng(seed)
    x0 = np.asarray(PB.x0, dtype=float)
    F = step_function(VEH, ACT, "euler")
    x = _retract(x0, 0.1 * rng.standard_normal(NDX))
    u = hover(VEH, ACT) + 0.1 * rng.standard_normal(NU)
    xn = _retract(F(x, u, PB.dt), 1e-3 * rng.standard_normal(NDX))
    P = costs.knot_parameters(PB)[-1]          # the final target's weights and position
    return x, u, xn, np.r_[PB.dt, P]


def _blocks(col: np.ndarray) -> dict:
    """The column-major blocks of one stage's LQ data."""
    out, o = {}, 0
    for name, rows, cols in (("A", NDX, NDX), ("B", NDX, NU), ("f", NDX, 1), ("Q", NDX, NDX),
                             ("S", NU, NDX), ("R", NU, NU), ("qx", NDX, 1), ("qu", NU, 1),
                             ("l", 1, 1)):
        out[name] = col[o:o + rows * cols].reshape(cols, rows).T
        o += rows * cols
    return out


def test_the_step_with_a_zero_disturbance_is_the_step_without():
    x, u, _, _ = _point(0)
    for step in ("euler", "rk4"):
        plain = np.array(step_function(VEH, ACT, step)(x, u, PB.dt)).ravel()
        with_d = np.array(step_function(VEH, ACT, step, True)(x, u, np.zeros(VEH.nv),
                                                              PB.dt)).ravel()
        np.testing.assert_array_equal(plain, with_d)
        # level attitude (R_IB = I): the disturbance d = S u_h acts as the controls u_h do
        x_rest = np.asarray(PB.x0, dtype=float)
        u_h = hover(VEH, ACT)
        by_u = np.array(step_function(VEH, ACT, step)(x_rest, u_h, PB.dt)).ravel()
        by_d = np.array(step_function(VEH, ACT, step, True)(x_rest, np.zeros(NU),
                                                            ACT.matrix @ u_h, PB.dt)).ravel()
        np.testing.assert_allclose(by_d, by_u, rtol=0, atol=1e-13)


def test_lq_data_are_the_first_order_model_of_the_gap():
    """f(x (+) e dx, u + e du) = f + e (A dx + B du) + O(e^2), on the manifold."""
    x, u, xn, p = _point(1)
    lq = lq_function(_model(PB), p.size)
    base = _blocks(np.array(lq(x, u, xn, p)).ravel())
    rng = np.random.default_rng(2)
    dx, du = rng.standard_normal(NDX), rng.standard_normal(NU)
    errors = []
    for eps in (1e-3, 1e-4):
        xe = _retract(x, eps * dx)
        moved = _blocks(np.array(lq(xe, u + eps * du, xn, p)).ravel())
        lin = base["f"].ravel() + eps * (base["A"] @ dx + base["B"] @ du)
        errors.append(np.abs(moved["f"].ravel() - lin).max())
    assert errors[1] < errors[0] / 50       # second order: 100x smaller for 10x smaller e


def test_lagrangian_hessian_with_zero_weights_is_gauss_newton_and_matches_the_gradient():
    """wc = 0, pi = 0: the Gauss-Newton data exactly.  wc = 1 and costates pi: its control
    rows are the derivative of the Lagrangian gradient (q + B' pi) in u (finite
    differences, seeded point)."""
    x, u, xn, p = _point(3)
    m = _model(PB)
    gn, lag = lq_function(m, p.size), lq_function(m, p.size, "lagrangian")
    none = np.zeros(0)
    np.testing.assert_array_equal(np.array(gn(x, u, xn, p)),
                                  np.array(lag(x, u, xn, p, none, none, np.zeros(NDX), 0.0)))
    pi = np.random.default_rng(4).standard_normal(NDX)
    H = _blocks(np.array(lag(x, u, xn, p, none, none, pi, 1.0)).ravel())

    def grad_u(uu):
        b = _blocks(np.array(gn(x, uu, xn, p)).ravel())
        return b["qu"].ravel() + b["B"].T @ pi, b["qx"].ravel() + b["A"].T @ pi

    eps = 1e-4
    for j in range(NU):
        e = np.zeros(NU)
        e[j] = eps
        (gu1, gx1), (gu0, gx0) = grad_u(u + e), grad_u(u - e)
        np.testing.assert_allclose((gu1 - gu0) / (2 * eps), H["R"][:, j], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose((gx1 - gx0) / (2 * eps), H["S"][j, :], rtol=1e-4, atol=1e-5)
    t_gn = terminal_lq_function(m, p.size - 1)
    t_lag = terminal_lq_function(m, p.size - 1, "lagrangian")
    np.testing.assert_array_equal(np.array(t_gn(x, p[1:])),
                                  np.array(t_lag(x, p[1:], none, none, 0.0)))


def test_bounded_cache_keeps_the_newest_and_forgets_on_request():
    cache = BoundedCache(2)
    built = []
    for k in ("a", "b", "a", "c"):
        cache.get_or_build(k, lambda k=k: built.append(k) or k.upper())
    assert built == ["a", "b", "c"] and "b" not in cache and "a" in cache and "c" in cache
    forget_all()
    assert len(cache) == 0
    with pytest.raises(ValueError):
        BoundedCache(0)


def test_newton_finish_certifies_the_same_optimum_in_fewer_iterations():
    """Gauss-Newton's linear tail against the Lagrangian finish (measured 46 and 16
    iterations at N = 10): the same certified optimum."""
    gn = solve_gn(PB, compile_c=False, hessian="gauss_newton")
    auto = solve_gn(PB, compile_c=False, hessian="auto")
    assert gn.success and auto.success
    assert auto.iterations <= gn.iterations // 2
    assert auto.cost() == pytest.approx(gn.cost(), rel=1e-9)
    assert auto.extra["kkt"]["stationarity"] <= 1e-6
    with pytest.raises(Exception, match="hessian must be one of"):
        solve_gn(PB, compile_c=False, hessian="exact")
