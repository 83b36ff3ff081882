"""MuJoCo as a third engine: conventions, the checks, that they can fail, the rollout."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("mujoco")
import mujoco  # noqa: E402

from qm_pin.validation import mujoco_engine as E  # noqa: E402
from qm_pin.cli import main  # noqa: E402
from qm_pin.model.params import TABLE_II  # noqa: E402
from qm_pin.validation.hand_model import draw_states  # noqa: E402


@pytest.fixture(scope="module")
def robot():
    return E.build_model(TABLE_II)


def test_model_from_the_urdf(robot):
    """Fixed links fused, free joint on base, masses and gravity of the parameter set."""
    m = robot.model
    assert (m.nq, m.nv, m.nbody) == (9, 8, 4)
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert m.body_mass.sum() == pytest.approx(TABLE_II.total_mass, abs=1e-15)
    assert m.body_mass[robot.base_id] == pytest.approx(TABLE_II.m + TABLE_II.m0, abs=1e-15)
    # link0's CoM (0, 0, -L0/2) pulls the fused base's CoM below B: m0 L0 / 2 / (m + m0)
    c = TABLE_II.m0 * TABLE_II.L0 / 2 / (TABLE_II.m + TABLE_II.m0)
    assert m.body_ipos[robot.base_id] == pytest.approx([0, 0, -c], abs=1e-15)
    # the rods' tiny axial inertia is kept (MuJoCo's floor is 1e-15), in the principal frame
    for link in ("link1", "link2"):
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)
        assert min(m.body_inertia[i]) == pytest.approx(TABLE_II.rod_axial_inertia, rel=1e-12)
    assert list(m.opt.gravity) == [0.0, 0.0, -TABLE_II.g]
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert np.all(m.dof_armature == 0) and np.all(m.dof_damping == 0)
    g5 = E.build_model(dataclasses.replace(TABLE_II, g=5.0))
    assert list(g5.model.opt.gravity) == [0.0, 0.0, -5.0]


def test_free_fall_fixes_the_velocity_conventions(robot):
    """At rest, tilted, no force: MuJoCo's linear qacc is gravity in the world frame, and
    Pinocchio's is gravity in B; MuJoCo's qvel[3:6] is the body-frame rate."""
    rng = np.random.default_rng(4)
    d = robot.data()
    for _ in range(5):
        quat = rng.normal(size=4)
        q = np.concatenate([rng.uniform(-1, 1, 3), quat / np.linalg.norm(quat), [0.0, 0.0]])
        R_IB = pin.Quaternion(q[3:7]).toRotationMatrix()
        E.set_state(robot, d, q, np.zeros(8))
        mujoco.mj_forward(robot.model, d)
        assert d.qacc[:3] == pytest.approx([0, 0, -TABLE_II.g], abs=1e-12)
        a = E.a_from_qacc(q, np.zeros(8), d.qacc)
        assert a[:3] == pytest.approx(R_IB.T @ [0, 0, -TABLE_II.g], abs=1e-12)
        # angular rate: spin about x_B; MuJoCo's body-frame angular velocity of the base
        w_B = np.array([0.7, 0.0, 0.0])
        E.set_state(robot, d, q, np.concatenate([np.zeros(3), w_B, [0, 0]]))
        mujoco.mj_forward(robot.model, d)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(robot.model, d, mujoco.mjtObj.mjOBJ_XBODY, robot.base_id,
                                 vel, 1)  # [rot, lin] in the body frame B
        assert vel[:3] == pytest.approx(w_B, abs=1e-12)


def test_quaternion_order_round_trip():
    q = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.9, 0.4, 0.5])
    qpos = E.qpos_from_q(q)
    assert list(qpos[3:7]) == [0.9, 0.1, 0.2, 0.3]
    assert np.array_equal(E.q_from_qpos(qpos), q)


def test_algebraic_checks_pass(robot):
    s = draw_states(200, 11)
    checks = E.algebraic_checks(TABLE_II, s, robot)
    assert len(checks) == 8
    for c in checks:
        assert c.passed, c
    by = {c.name: c for c in checks}
    # measured 2.3e-15 (1000 states, seed 0): round-off, far below the tolerance
    assert by["mj_inverse: inverse dynamics vs pinocchio"].max_rel_error < 1e-13
    assert by["mj_fullM: mass matrix vs hand model"].max_abs_error < 1e-14


def test_joint_friction_from_the_urdf():
    """With b1, b2 > 0 the URDF's damping is MuJoCo's dof_damping: the checks still pass
    (off against Pinocchio, on against the hand model's friction terms), and so does the
    rollout against the plant's viscous friction."""
    p = dataclasses.replace(TABLE_II, b1=0.02, b2=0.01)
    robot = E.build_model(p)
    assert list(robot.model.dof_damping[6:]) == [0.02, 0.01]
    for c in E.algebraic_checks(p, draw_states(30, 3, p), robot):
        assert c.passed, c
    assert E.rollout_error(E.rollout(p, t_final=0.2, dt=1e-3)).max() < E.ROLLOUT_TOLERANCE


def test_the_checks_can_fail():
    """A 1 mg heavier base, or qvel's linear part read in B, is caught by the checks."""
    s = draw_states(30, 2)
    heavy = E.build_model(TABLE_II)
    heavy.model.body_mass[heavy.base_id] += 1e-6
    failed = {c.name for c in E.algebraic_checks(TABLE_II, s, heavy) if not c.passed}
    assert "mj_inverse: inverse dynamics vs pinocchio" in failed
    assert "mj_fullM: mass matrix vs hand model" in failed

    robot = E.build_model(TABLE_II)
    orig = E.velocity_map
    try:
        E.velocity_map = lambda q: np.eye(8)  # linear velocity taken as expressed in B
        failed = {c.name for c in E.algebraic_checks(TABLE_II, s, robot) if not c.passed}
    finally:
        E.velocity_map = orig
    assert {"mj_inverse: inverse dynamics vs pinocchio",
            "mj_forward: forward dynamics vs pinocchio"} <= failed


def test_rollout_difference_is_truncation_error(robot):
    """MuJoCo RK4 and the Pinocchio RK4 plant converge to each other as dt^2 (0.2 s)."""
    errs = [E.rollout_error(E.rollout(TABLE_II, t_final=0.2, dt=dt)).max()
            for dt in (2e-3, 1e-3)]
    assert errs[1] < E.ROLLOUT_TOLERANCE
    assert 3.5 < errs[0] / errs[1] < 4.5  # measured 4.00
    traj = E.rollout(TABLE_II, t_final=0.05, dt=1e-3)
    assert int(traj["callback_calls"]) == 4 * 50  # the wrench is set at each RK4 stage
    assert mujoco.get_mjcb_control() is None  # the callback is removed afterwards


def test_rollout_catches_a_wrong_gyroscopic_sign(monkeypatch):
    """The rotors' gyroscopic moment with its sign flipped (about 1e-5 N m here) makes the
    engines differ by far more than the tolerance, and the difference does not shrink with dt:
    the rollout checks the physics, not only the integrators."""
    orig = E.rotor_wrench_I
    monkeypatch.setattr(E, "rotor_wrench_I", lambda p, R, c, w, W: orig(p, R, c, -w, W))
    errs = [E.rollout_error(E.rollout(TABLE_II, t_final=0.2, dt=dt)).max()
            for dt in (2e-3, 1e-3)]
    assert errs[1] > 100 * E.ROLLOUT_TOLERANCE
    assert errs[0] / errs[1] < 1.5


def test_cli_engine_mujoco(tmp_path, capsys):
    out = tmp_path / "mj.json"
    assert main(["validate", "--engine", "mujoco", "--samples", "40", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "mj_inverse: inverse dynamics vs pinocchio" in text and "PASS" in text
    report = json.loads(out.read_text())
    assert report["engine"] == "mujoco" and report["passed"]
    assert len(report["checks"]) == 10
    assert 1.8 < report["rollout"]["order"] < 2.2
    # the table of docs/validation.md: the same rows, and the rollout's figures (independent
    # of the samples; truncation error, not round-off, so stable to 3 digits)
    page = Path(__file__).resolve().parent.parent / "docs" / "validation.md"
    block = page.read_text(encoding="utf-8").split("## A third engine: MuJoCo")[1].split("```")[1]
    rows = {line[:71].strip(): line[71:].split() for line in block.strip().splitlines()[1:]}
    assert list(rows) == [c["name"] for c in report["checks"]]
    for c in report["checks"][-2:]:
        assert float(rows[c["name"]][0]) == pytest.approx(c["max_abs_error"], rel=2e-3)


def test_missing_mujoco_is_one_line(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    assert main(["validate", "--engine", "mujoco", "--samples", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'qm-pin[mujoco]'" in err[0]
