"""The hand-derived model against Pinocchio, and physical properties of the dynamics."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from qm_pin.model import actuation as A
from qm_pin.model import newton_euler as NE
from qm_pin.model.dynamics import exact_functions, paper_functions
from qm_pin.model.params import TABLE_II
from qm_pin.model.robot import load_robot, random_state


def _np(x) -> np.ndarray:
    return np.array(x, dtype=float).squeeze()


def test_numpy_and_casadi_paths_agree_with_pinocchio(robot, rng):
    model, data = robot.model, robot.data()
    F = exact_functions(TABLE_II)
    for _ in range(30):
        q, v, a = random_state(robot, rng)
        tau = rng.uniform(-1, 1, 8)
        ref = pin.rnea(model, data, q, v, a)
        np.testing.assert_allclose(NE.inverse_dynamics_exact(TABLE_II, q, v, a), ref, atol=1e-12)
        np.testing.assert_allclose(_np(F["id"](q, v, a)), ref, atol=1e-12)
        np.testing.assert_allclose(_np(F["b"](q, v)), pin.nle(model, data, q, v), atol=1e-12)
        a_pin = pin.aba(model, data, q, v, tau)
        np.testing.assert_allclose(_np(F["fd"](q, v, tau)), a_pin,
                                   atol=1e-9 * max(1.0, np.abs(a_pin).max()))


def test_symbolic_mx_evaluation_matches_sx():
    q, v, a = ca.MX.sym("q", 9), ca.MX.sym("v", 8), ca.MX.sym("a", 8)
    f_mx = ca.Function("id", [q, v, a], [NE.inverse_dynamics_exact(TABLE_II, q, v, a)])
    robot = load_robot()
    x = random_state(robot, np.random.default_rng(3))
    np.testing.assert_allclose(_np(f_mx(*x)), _np(exact_functions()["id"](*x)), atol=1e-13)


@pytest.mark.parametrize("th2", [0.3, np.pi / 2, -np.pi / 2, 2.5])
def test_mass_matrix_symmetric_positive_definite(robot, rng, th2):
    model, data = robot.model, robot.data()
    for _ in range(10):
        q, _, _ = random_state(robot, rng)
        q[8] = th2
        Mq = _np(exact_functions()["M"](q))
        np.testing.assert_allclose(Mq, Mq.T, atol=1e-15)  # symmetric to round-off
        M_pin = pin.crba(model, data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        np.testing.assert_allclose(Mq, M_pin, atol=1e-15)
        assert np.linalg.eigvalsh(Mq).min() > 0
        np.linalg.cholesky(Mq)


def _rk4(f, q, v, dt, model):
    def deriv(q_, v_):
        return v_, f(q_, v_)

    k1v, k1a = deriv(q, v)
    k2v, k2a = deriv(pin.integrate(model, q, k1v * dt / 2), v + k1a * dt / 2)
    k3v, k3a = deriv(pin.integrate(model, q, k2v * dt / 2), v + k2a * dt / 2)
    k4v, k4a = deriv(pin.integrate(model, q, k3v * dt), v + k3a * dt)
    dv = (k1v + 2 * k2v + 2 * k3v + k4v) / 6
    return pin.integrate(model, q, dv * dt), v + dt * (k1a + 2 * k2a + 2 * k3a + k4a) / 6


def test_free_space_conserves_momentum_and_energy(rng):
    """No thrust, no gravity: centroidal momentum (linear and angular) and energy constant."""
    p = TABLE_II.replace(g=0.0)
    robot = load_robot(p)
    model, data = robot.model, robot.data()
    fd = exact_functions(p)["fd"]
    q, v, _ = random_state(robot, rng, speed=1.0)
    f = lambda q_, v_: _np(fd(q_, v_, np.zeros(8)))

    def invariants(q_, v_):
        h = pin.computeCentroidalMomentum(model, data, q_, v_).vector.copy()
        # centroidal angular momentum is about the moving CoM: shift to the fixed origin
        c = data.com[0]
        L_origin = h[3:] + np.cross(c, h[:3])
        energy = pin.computeKineticEnergy(model, data, q_, v_)
        return np.concatenate([h[:3], L_origin]), energy

    h0, e0 = invariants(q, v)
    for _ in range(400):  # 0.4 s at 1 ms
        q, v = _rk4(f, q, v, 1e-3, model)
    h1, e1 = invariants(q, v)
    np.testing.assert_allclose(h1, h0, atol=1e-9)
    assert abs(e1 - e0) < 1e-8 * max(1.0, e0)
    assert np.abs(v).max() > 0.1  # it really moved


def test_free_fall_every_body_accelerates_at_minus_g(robot, rng):
    """With gravity and no thrust, from rest, each body's classical acceleration is -g e_z."""
    model, data = robot.model, robot.data()
    fd = exact_functions()["fd"]
    for _ in range(10):
        q, _, _ = random_state(robot, rng)
        v = np.zeros(8)
        a = _np(fd(q, v, np.zeros(8)))
        pin.forwardKinematics(model, data, q, v, a)
        pin.updateFramePlacements(model, data)
        for name in ("base", "link1", "link2", "ee"):
            acc = pin.getFrameClassicalAcceleration(model, data, model.getFrameId(name),
                                                    pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(acc.linear, [0, 0, -TABLE_II.g], atol=1e-9)
            # 1e-8: the 1e-9 kg m^2 axial rod inertia makes M ill-conditioned (~1e6)
            np.testing.assert_allclose(acc.angular, 0, atol=1e-8)


def test_free_fall_centre_of_mass_with_velocity(robot, rng):
    model, data = robot.model, robot.data()
    fd = exact_functions()["fd"]
    q, v, _ = random_state(robot, rng)
    a = _np(fd(q, v, np.zeros(8)))
    pin.centerOfMass(model, data, q, v, a)
    np.testing.assert_allclose(data.acom[0], [0, 0, -TABLE_II.g], atol=1e-9)


def test_hover_needs_total_weight_and_a_pitch_moment():
    """At rest, level, arm home: thrust = total weight, and a moment about +y_B that holds
    the arm, whose weight acts behind the body (x_B < 0)."""
    q0 = pin.neutral(load_robot().model)
    tau = NE.inverse_dynamics_exact(TABLE_II, q0, np.zeros(8), np.zeros(8))
    p = TABLE_II
    assert tau[2] == pytest.approx(p.total_mass * p.g, rel=1e-14)
    gravity_moment_y = p.g * (p.m1 * (-p.L1 / 2) + p.m2 * (-p.L1))  # (r x m g)_y = x m g
    assert gravity_moment_y < 0
    assert tau[4] == pytest.approx(-gravity_moment_y, rel=1e-12)
    np.testing.assert_allclose(tau[[0, 1, 3, 5]], 0, atol=1e-15)


def test_paper_variant_equals_exact_when_level_and_still(rng):
    """At eta = 0, eta_dot = 0 the small-angle equations are exact (J = I, J_dot = 0)."""
    robot = load_robot()
    F_exact, F_paper = exact_functions(), paper_functions()
    for _ in range(5):
        x = np.concatenate([rng.uniform(-1, 1, 3), np.zeros(3), rng.uniform(-2, 2, 2)])
        xd = np.concatenate([rng.uniform(-1, 1, 3), np.zeros(3), rng.uniform(-2, 2, 2)])
        u = np.concatenate([[6.0], rng.uniform(-0.05, 0.05, 5)])
        q = np.concatenate([x[:3], [0, 0, 0, 1], x[6:]])
        v = np.concatenate([xd[:3], np.zeros(3), xd[6:]])
        a = _np(F_exact["fd_u"](q, v, u))
        xdd = _np(F_paper["fd_u"](x, xd, u))
        np.testing.assert_allclose(xdd[3:], a[3:], atol=1e-10)
        np.testing.assert_allclose(xdd[:3], a[:3] + np.cross(v[3:6], v[:3]), atol=1e-10)
    assert robot.model.nv == 8


def test_each_misprint_changes_the_dynamics(robot, rng):
    q, v, a = random_state(robot, rng)
    ref = NE.inverse_dynamics_exact(TABLE_II, q, v, a)
    for name in NE.Misprints.names():
        got = NE.inverse_dynamics_exact(TABLE_II, q, v, a, NE.Misprints(**{name: True}))
        assert np.abs(got - ref).max() > 1e-6, name


def test_mixer_inverts_and_matches_rotor_sum(rng):
    p = TABLE_II
    G = A.mixer_matrix(p)
    W = rng.uniform(100, 400, 4)
    T, Ta = A.wrench_from_speeds_squared(p, W ** 2)
    np.testing.assert_allclose(A.speeds_squared_from_wrench(p, T, Ta), W ** 2, rtol=1e-12)
    forces = p.b * W ** 2
    assert T == pytest.approx(forces.sum())
    assert Ta[0] == pytest.approx(p.d * (forces[3] - forces[1]))
    assert Ta[1] == pytest.approx(p.d * (forces[2] - forces[0]))
    assert np.linalg.matrix_rank(G) == 4


def test_generalized_force_includes_rotor_gyroscope(rng):
    p = TABLE_II
    W = np.array([300.0, 280.0, 310.0, 290.0])
    w_B = np.array([0.5, -0.3, 0.2])
    tau = A.generalized_force(p, w_B, W, [0.1, -0.2])
    Omega = W[0] - W[1] + W[2] - W[3]
    T, Ta = A.wrench_from_speeds_squared(p, W ** 2)
    np.testing.assert_allclose(tau[:3], [0, 0, T])
    np.testing.assert_allclose(tau[3:6], Ta + [-p.Ir * w_B[1] * Omega, p.Ir * w_B[0] * Omega, 0])
    np.testing.assert_allclose(tau[6:], [0.1, -0.2])
