"""Kinematics: eqs. 1-5 against Pinocchio and yourdfpy, and the geometry of docs/conventions.md."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from qm_pin.model import kinematics as K
from qm_pin.model.params import TABLE_II
from qm_pin.model.robot import random_state
from qm_pin.model.urdf import URDF_PATH


def _rpy(rng):
    return rng.uniform(-np.pi, np.pi, 3)


def test_eq1_is_transpose_of_zyx(rng):
    for _ in range(20):
        phi, theta, psi = _rpy(rng)
        R_IB = K.R_IB_from_euler(phi, theta, psi)
        np.testing.assert_allclose(R_IB, pin.rpy.rpyToMatrix(phi, theta, psi), atol=1e-15)
        np.testing.assert_allclose(K.R_BI_from_euler(phi, theta, psi), R_IB.T, atol=0)
        np.testing.assert_allclose(R_IB.T @ R_IB, np.eye(3), atol=1e-15)


def test_eq1_as_printed_is_wrong_only_in_entry_31(rng):
    phi, theta, psi = _rpy(rng)
    diff = np.abs(K.R_BI_as_printed(phi, theta, psi) - K.R_BI_from_euler(phi, theta, psi))
    assert diff[2, 0] > 1e-3
    diff[2, 0] = 0
    assert diff.max() < 1e-15


def test_eq2_maps_euler_rates_to_body_rates(rng):
    """skew(w_B) = R_IB^T dR_IB/dt, with dR/dt by central differences of the Euler path."""
    for _ in range(10):
        eta, eta_dot = _rpy(rng), rng.uniform(-2, 2, 3)
        h = 1e-6
        dR = (K.R_IB_from_euler(*(eta + h * eta_dot)) - K.R_IB_from_euler(*(eta - h * eta_dot)))
        W = K.R_IB_from_euler(*eta).T @ dR / (2 * h)
        w_B = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(K.euler_rate_jacobian(eta[0], eta[1]) @ eta_dot, w_B,
                                   atol=1e-8)


def test_euler_rate_jacobian_dot_by_differences(rng):
    eta, eta_dot = _rpy(rng), rng.uniform(-2, 2, 3)
    h = 1e-6
    J = lambda e: K.euler_rate_jacobian(e[0], e[1])
    numeric = (J(eta + h * eta_dot) - J(eta - h * eta_dot)) / (2 * h)
    np.testing.assert_allclose(K.euler_rate_jacobian_dot(eta[0], eta[1], eta_dot[0],
                                                         eta_dot[1]), numeric, atol=1e-8)


def test_home_geometry_matches_the_conventions():
    p = TABLE_II
    (_, p0), (_, p1), (R2, p2) = K.arm_frames_B(p, 0.0, 0.0)
    np.testing.assert_allclose(p0, [0, 0, -p.L0], atol=1e-15)
    np.testing.assert_allclose(p1, [-p.L1, 0, -p.L0], atol=1e-15)
    np.testing.assert_allclose(p2, [-p.L1, 0, -p.L0 - p.L2], atol=1e-15)
    # joint-1 axis z0 = x_B; joint-2 axis z1 = y_B at home
    R_B0, _ = K.A_0B(p)
    np.testing.assert_allclose(R_B0[:, 2], [1, 0, 0])
    R_B1 = K.arm_frames_B(p, 0.0, 0.0)[1][0]
    np.testing.assert_allclose(R_B1[:, 2], [0, 1, 0], atol=1e-15)


def test_positive_angles_follow_the_right_hand_rule():
    p = TABLE_II
    # th1 > 0 about +x_B swings the hanging arm towards +y_B; th2 > 0 about +y_B towards -x_B.
    assert K.ee_pose_B(p, 0.3, 0.0)[1][1] > 0
    assert K.ee_pose_B(p, 0.0, 0.3)[1][0] < -p.L1


def test_ee_pose_three_ways(robot, rng):
    """DH chain (eqs. 3-5), Pinocchio and yourdfpy agree to 1e-12 at random configurations."""
    model, data = robot.model, robot.data()
    urdf = yourdfpy.URDF.load(str(URDF_PATH), load_meshes=False)
    fid = model.getFrameId("ee")
    for _ in range(50):
        q, _, _ = random_state(robot, rng)
        R_I_ee, p_ee_I = K.ee_pose_I_from_q(TABLE_II, q)
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(data.oMf[fid].translation, p_ee_I, atol=1e-12)
        np.testing.assert_allclose(data.oMf[fid].rotation, R_I_ee, atol=1e-12)
        urdf.update_cfg({"joint1": q[7], "joint2": q[8]})
        T_B_ee = urdf.get_transform("ee", "base")
        T_I_B = pin.XYZQUATToSE3(q[:7]).homogeneous
        T_I_ee = T_I_B @ T_B_ee
        np.testing.assert_allclose(T_I_ee[:3, 3], p_ee_I, atol=1e-12)
        np.testing.assert_allclose(T_I_ee[:3, :3], R_I_ee, atol=1e-12)


def test_printed_chain_needs_the_joint1_offset():
    p = TABLE_II
    _, p_printed = K.compose(K.compose(K.A_0B(p), K.A_10(p, 0.0)), K.A_21(p, 0.0))
    _, p_home = K.ee_pose_B(p, 0.0, 0.0)
    assert np.linalg.norm(p_printed - p_home) == pytest.approx(np.sqrt(2) * p.L2)


def test_com_matches_pinocchio(robot, rng):
    model, data = robot.model, robot.data()
    for _ in range(10):
        q, _, _ = random_state(robot, rng)
        R_IB = pin.Quaternion(q[3:7]).toRotationMatrix()
        expected = q[:3] + R_IB @ K.com_B(TABLE_II, q[7], q[8])
        np.testing.assert_allclose(pin.centerOfMass(model, data, q), expected, atol=1e-14)
