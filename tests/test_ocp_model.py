"""The OCP's dynamics are the validated model: SE(3) integration, thrust map, hover, steps."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from ocp import lie
from ocp.model import NQ, hover_controls, hover_state, step_function, thrust_map
from qm_pin.model.actuation import generalized_force
from qm_pin.model.params import TABLE_II


def _random_state(robot, rng):
    q = pin.randomConfiguration(robot.model, -np.ones(NQ), np.ones(NQ))
    return q, rng.uniform(-2, 2, 8)


def test_se3_integrate_matches_pinocchio(robot, rng):
    q_s, dq_s = ca.SX.sym("q", 9), ca.SX.sym("dq", 8)
    f = ca.Function("f", [q_s, dq_s], [lie.integrate(q_s, dq_s)])
    for scale in (1.0, 1e-3, 1e-9, 0.0):
        q, _ = _random_state(robot, rng)
        dq = rng.normal(size=8) * scale
        assert np.allclose(np.array(f(q, dq)).ravel(), pin.integrate(robot.model, q, dq),
                           atol=1e-13)


def test_se3_integrate_has_finite_jacobian_at_zero(robot, rng):
    q_s, dq_s = ca.SX.sym("q", 9), ca.SX.sym("dq", 8)
    J = ca.Function("J", [q_s, dq_s], [ca.jacobian(lie.integrate(q_s, dq_s), dq_s)])
    q, _ = _random_state(robot, rng)
    Jq = np.array(J(q, np.zeros(8)))
    assert np.all(np.isfinite(Jq))
    # first order: pin.integrate(q, eps e_i) - q = J e_i eps
    eps = 1e-7
    for i in range(8):
        e = np.zeros(8)
        e[i] = eps
        assert np.allclose((pin.integrate(robot.model, q, e) - q) / eps, Jq[:, i], atol=1e-6)


def test_thrust_map_matches_rotor_model_without_gyro():
    """tau = S u equals actuation.generalized_force at zero body rate (no gyroscopic term)."""
    rng = np.random.default_rng(3)
    F = rng.uniform(0.5, 3.0, 4)
    tau_j = rng.uniform(-0.3, 0.3, 2)
    W = np.sqrt(F / TABLE_II.b)
    ref = generalized_force(TABLE_II, np.zeros(3), W, tau_j)
    assert np.allclose(thrust_map(TABLE_II) @ np.r_[F, tau_j], ref, atol=1e-12)


def test_hover_equilibrium_is_static_and_needs_pitch_moment(robot):
    x_h, u_h = hover_state(), hover_controls()
    data = robot.model.createData()
    g = pin.rnea(robot.model, data, x_h[:NQ], np.zeros(8), np.zeros(8))
    assert np.allclose(thrust_map(TABLE_II) @ u_h, g, atol=1e-12)
    assert np.isclose(u_h[:4].sum(), TABLE_II.total_mass * TABLE_II.g)
    # the arm's CoM behind the body: rotor 3 (at -d x_B) pushes more than rotor 1
    assert u_h[2] - u_h[0] > 0.1
    x_next = np.array(step_function(TABLE_II, "euler")(x_h, u_h, 0.04)).ravel()
    assert np.allclose(x_next, x_h, atol=1e-12)


def test_euler_step_is_crocoddyls_semi_implicit_euler(robot, rng):
    F = step_function(TABLE_II, "euler")
    data = robot.model.createData()
    for _ in range(5):
        q, v = _random_state(robot, rng)
        u = np.r_[rng.uniform(0, 3.7, 4), rng.uniform(-0.5, 0.5, 2)]
        a = pin.aba(robot.model, data, q, v, thrust_map(TABLE_II) @ u)
        v_next = v + a * 0.04
        q_next = pin.integrate(robot.model, q, v_next * 0.04)
        assert np.allclose(np.array(F(np.r_[q, v], u, 0.04)).ravel(), np.r_[q_next, v_next],
                           atol=1e-10)


@pytest.mark.parametrize("dt", [0.02, 0.01])
def test_rk4_step_converges_to_fine_integration(robot, rng, dt):
    """RK4's one-step error against 200 semi-implicit Euler substeps shrinks with dt."""
    F4, Fe = step_function(TABLE_II, "rk4"), step_function(TABLE_II, "euler")
    q, v = _random_state(robot, rng)
    v *= 0.3
    x = np.r_[q, v]
    u = hover_controls() + np.r_[0.2, -0.1, 0.1, 0.0, 0.01, -0.01]
    x_fine = x.copy()
    for _ in range(2000):
        x_fine = np.array(Fe(x_fine, u, dt / 2000)).ravel()
    x_rk4 = np.array(F4(x, u, dt)).ravel()
    x_eul = np.array(Fe(x, u, dt)).ravel()
    assert np.abs(x_rk4 - x_fine).max() < 0.1 * np.abs(x_eul - x_fine).max()
