"""qm_pin.model.multibody: the project's own rigid-body algorithms (forward kinematics, RNEA, CRBA,
ABA) of any free-flying Pinocchio model, against Pinocchio's and the paper's hand model.

Every comparison runs at seeded random states (unit quaternion, joints in [-pi, pi], v, a,
tau standard normal), on numpy floats and on the CasADi SX Functions alike.  Errors are
relative to the largest entry of the reference (or 1); each tolerance is about 10 times the
largest error measured over the six models (in brackets).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import generated_vehicle
from qm_pin.infra.errors import ModelError
from qm_pin.model.multibody import Multibody
from qm_pin.model.pincasadi import GENERATOR_GRAVITY, parse_model, read_urdf
from qm_pin.model.robot import load_robot, package_dirs

SEED = 20261221
STATES = 40


def _share(path: str) -> str:
    for share in package_dirs():
        candidate = f"{share}/example-robot-data/robots/{path}"
        try:
            return read_urdf(candidate)
        except ModelError:
            continue
    pytest.skip(f"example-robot-data's {path} is not installed")


def _axis_tree() -> str:
    """A tree on a free flyer with every supported one-dof joint: revolute about x, y, z and
    about an unaligned axis, prismatic along x and along an unaligned axis, two branches,
    rotated placements and off-centre inertias (products of inertia)."""
    def link(name, m, xyz):
        return (f'<link name="{name}"><inertial><origin xyz="{xyz}" rpy="0.1 -0.2 0.3"/>'
                f'<mass value="{m}"/><inertia ixx="0.02" iyy="0.03" izz="0.04" ixy="0.001" '
                f'ixz="-0.002" iyz="0.003"/></inertial></link>')

    def joint(name, kind, parent, child, xyz, rpy, axis):
        return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
                f'<child link="{child}"/><origin xyz="{xyz}" rpy="{rpy}"/>'
                f'<axis xyz="{axis}"/><limit lower="-1" upper="1" effort="3" '
                f'velocity="5"/></joint>')

    parts = [link("base", 1.5, "0.01 -0.02 0.03"), link("a1", 0.3, "0.1 0 0"),
             link("a2", 0.2, "0 0.1 0"), link("a3", 0.1, "0 0 -0.1"),
             link("b1", 0.25, "0.05 0.05 0"), link("b2", 0.15, "0 0 0.05"),
             link("b3", 0.05, "0.02 0 0"), '<link name="tip"/>',
             joint("ra", "revolute", "base", "a1", "0.1 0 -0.05", "0 0 0.4", "1 0 0"),
             joint("rb", "revolute", "a1", "a2", "0.2 0 0", "0.3 0 0", "0 1 0"),
             joint("pc", "prismatic", "a2", "a3", "0 0.2 0", "0 0.5 0", "1 0 0"),
             joint("rd", "revolute", "base", "b1", "-0.1 0.05 0", "0.2 0.1 -0.3",
                   "0.6 0 0.8"),
             joint("pe", "prismatic", "b1", "b2", "0 0 0.1", "0 0 0", "0 0.8 0.6"),
             joint("rf", "revolute", "b2", "b3", "0 0 0.1", "0 0 0", "0 0 -1"),
             '<joint name="tip_joint" type="fixed"><parent link="a3"/><child link="tip"/>'
             '<origin xyz="0 0 -0.2" rpy="0.5 0 0"/></joint>']
    return '<?xml version="1.0"?><robot name="tree">' + "".join(parts) + "</robot>"


MODELS = {
    "borinot": lambda: parse_model(_share("borinot_description/urdf/borinot_flying_arm_2.urdf")),
    "iris": lambda: parse_model(_share("iris_description/robots/iris_simple.urdf")),
    "hextilt": lambda: parse_model(_share("hextilt_description/urdf/hextilt_flying_arm_5.urdf")),
    "generated": lambda: parse_model(generated_vehicle.urdf()),
    "tree": lambda: parse_model(_axis_tree()),
    "paper": lambda: load_robot().model,
}


def _states(model, n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = pin.neutral(model)
        q[:3] = rng.uniform(-1, 1, 3)
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
        q[7:] = rng.uniform(-np.pi, np.pi, model.nq - 7)
        yield q, rng.normal(size=model.nv), rng.normal(size=model.nv), rng.normal(size=model.nv)


def _rel(x, ref) -> float:
    return float(np.abs(np.asarray(x) - ref).max() / max(1.0, np.abs(ref).max()))


def _sym(M):
    return np.triu(M) + np.triu(M, 1).T


@pytest.fixture(scope="module", params=sorted(MODELS))
def model(request):
    return request.param, MODELS[request.param]()


#: Largest relative error allowed, per quantity.
TOL = {"rnea": 1e-14, "nle": 1e-14, "crba": 5e-15, "aba": 3e-14, "fd_crba": 5e-11,
       "frame": 1e-14}


def test_dynamics_equal_pinocchio_on_numpy_and_casadi(model):
    """rnea [8.6e-16], nle [7.2e-16], crba [5.2e-16], aba [2.5e-15] and the forward dynamics
    by CRBA + LDL^T [3.5e-12: the paper's ill-conditioned mass matrix, its rods' 1e-9 kg m^2
    axial inertia; 3.6e-15 elsewhere] agree with pin.rnea, pin.nle, pin.crba and pin.aba,
    on numpy and through the SX Functions."""
    name, m = model
    data, body = m.createData(), Multibody(m)
    F = body.functions()
    F_crba = body.functions(forward="crba")
    err = dict.fromkeys(TOL, 0.0)
    for q, v, a, tau in _states(m, STATES, SEED):
        ref = {"rnea": pin.rnea(m, data, q, v, a), "nle": pin.nle(m, data, q, v),
               "crba": _sym(pin.crba(m, data, q)), "aba": pin.aba(m, data, q, v, tau)}
        ref["fd_crba"] = ref["aba"]
        ours = {"rnea": [body.rnea(q, v, a), F["rnea"](q, v, a)],
                "nle": [body.nle(q, v), F["nle"](q, v)],
                "crba": [body.crba(q), F["crba"](q)],
                "aba": [body.aba(q, v, tau), F["fd"](q, v, tau)],
                "fd_crba": [body.fd_crba(q, v, tau), F_crba["fd"](q, v, tau)]}
        for key, values in ours.items():
            for x in values:
                err[key] = max(err[key], _rel(np.array(x).reshape(np.shape(ref[key])),
                                              ref[key]))
    for key, tol in TOL.items():
        if key != "frame":
            assert err[key] < tol, (name, key, err[key])


def test_every_frame_placement_equals_pinocchio(model):
    """oMf of every frame of the model [6.7e-16], numpy and SX."""
    name, m = model
    data, body = m.createData(), Multibody(m)
    names = [f.name for f in m.frames]
    F = body.functions(frames=names)
    worst = 0.0
    for q, *_ in _states(m, 10, SEED + 1):
        pin.framesForwardKinematics(m, data, q)
        for frame in names:
            ref = data.oMf[m.getFrameId(frame)]
            R, p = body.frame_placement(q, frame)
            R_sx, p_sx = F[f"frame_{frame}"](q)
            for got, want in ((R, ref.rotation), (p, ref.translation),
                              (np.array(R_sx), ref.rotation), (np.array(p_sx).ravel(),
                                                                 ref.translation)):
                worst = max(worst, _rel(got, want))
    assert worst < TOL["frame"], (name, worst)


def test_aba_derivatives_equal_pinocchio(model):
    """The CasADi Jacobians of the ABA that the solvers use -- d a / d dq through the
    free-flyer retraction q (+) dq (qm_pin.model.lie.integrate), d a / d v, d a / d tau --
    equal pin.computeABADerivatives [2.9e-12 on the paper's ill-conditioned model, 4.2e-13
    elsewhere]."""
    from qm_pin.model.lie import integrate

    name, m = model
    data, body = m.createData(), Multibody(m)
    q, v, tau, dq = (ca.SX.sym(n, k) for n, k in (("q", m.nq), ("v", m.nv), ("tau", m.nv),
                                                   ("dq", m.nv)))
    acc = body.aba(integrate(q, dq), v, tau)
    J = ca.Function("J", [q, v, tau], [ca.substitute(ca.jacobian(acc, ca.vertcat(dq, v, tau)),
                                                     dq, ca.DM.zeros(m.nv))])
    worst = 0.0
    for qn, vn, _, taun in _states(m, 10, SEED + 2):
        ref = np.hstack(pin.computeABADerivatives(m, data, qn, vn, taun))
        worst = max(worst, _rel(np.array(J(qn, vn, taun)), ref))
    assert worst < 3e-11, (name, worst)


def test_free_fall_and_statics(model):
    """Physics without Pinocchio: at rest with no force every body falls at g,
    a = (R_IB^T g, 0, 0, ...) [measured exactly]; the force part of g(q) = rnea(q, 0, 0),
    rotated to the world, is the total weight -m g whatever the joints [1.1e-15 of m g]."""
    name, m = model
    body = Multibody(m)
    g_I = np.array(body.gravity[0])
    mass = sum(float(i.mass) for i in m.inertias)
    for q, *_ in _states(m, 5, SEED + 3):
        R_IB = pin.Quaternion(q[3:7]).toRotationMatrix()
        a = body.aba(q, np.zeros(m.nv), np.zeros(m.nv))
        np.testing.assert_allclose(a[:3], R_IB.T @ g_I, rtol=0, atol=1e-13)
        np.testing.assert_allclose(a[3:], 0.0, rtol=0, atol=1e-13)
        G = body.gravity_torques(q)
        np.testing.assert_allclose(R_IB @ G[:3], -mass * g_I, rtol=0, atol=1e-14 * mass * 9.81)


def test_gravity_is_the_generators_and_the_urdf_default():
    """A URDF parsed by Pinocchio carries gravity (0, 0, -9.81) m/s^2: the generator's
    GENERATOR_GRAVITY, so the vehicle's dynamics are the generator's."""
    body = Multibody(parse_model(generated_vehicle.urdf()))
    assert body.gravity == ((0.0, 0.0, -GENERATOR_GRAVITY), (0.0, 0.0, 0.0))


# ----------------------------------------------------------------------- the paper's model
def test_paper_model_equals_the_hand_derived_one():
    """Multibody of the paper's URDF against qm_pin.model.dynamics (hand-derived Newton-Euler) and
    the DH end-effector pose of qm_pin.model.kinematics [fd 6.5e-16, b 3.3e-16, M 1.4e-17,
    ee 5.3e-16]."""
    from qm_pin.model.dynamics import exact_functions
    from qm_pin.model.kinematics import ee_pose_I_from_q
    from qm_pin.model.params import TABLE_II

    robot = load_robot()
    body, F = Multibody(robot.model), exact_functions()
    worst = dict(fd=0.0, b=0.0, M=0.0, ee=0.0)
    for q, v, _, tau in _states(robot.model, STATES, SEED + 4):
        worst["fd"] = max(worst["fd"], _rel(body.aba(q, v, tau), np.array(F["fd"](q, v, tau))
                                            .ravel()))
        worst["b"] = max(worst["b"], _rel(body.nle(q, v), np.array(F["b"](q, v)).ravel()))
        worst["M"] = max(worst["M"], _rel(body.crba(q), np.array(F["M"](q))))
        R, p = ee_pose_I_from_q(TABLE_II, q)
        R_mb, p_mb = body.frame_placement(q, "ee")
        worst["ee"] = max(worst["ee"], _rel(R_mb, np.asarray(R)), _rel(p_mb, np.asarray(p)))
    assert worst["fd"] < 1e-14 and worst["b"] < 5e-15 and worst["M"] < 2e-16, worst
    assert worst["ee"] < 5e-15, worst


# ----------------------------------------------------------------------- bad models
def test_joints_it_cannot_handle_are_named():
    text = generated_vehicle.urdf().replace('type="revolute"', 'type="continuous"', 1)
    with pytest.raises(ModelError, match="joint 'shoulder' of type JointModelRUBY"):
        Multibody(parse_model(text))
    with pytest.raises(ModelError, match="the root must be a free flyer"):
        Multibody(parse_model(generated_vehicle.urdf(), "fixed"))
    with pytest.raises(ModelError, match="no frame named 'nope'"):
        Multibody(parse_model(generated_vehicle.urdf())).frame_placement(np.zeros(10), "nope")


# ----------------------------------------------------------------------- the OCP's vehicles
def test_urdf_vehicle_functions_are_pinocchios_without_the_generator(monkeypatch):
    """ocp's URDF vehicle: fd = pin.aba, nle = pin.nle (gravity 9.81 m/s^2 along -z, as the
    generator's), ee_pose = the frame's oMf (R, p), with the generator out of reach."""
    import qm_pin.model.pincasadi
    from ocp.vehicle import Vehicle, _urdf_vehicle

    def no_generator(*args, **kwargs):
        raise AssertionError("the Pinocchio-CasADi generator was asked for")

    for name in ("pinocchio_functions", "generator"):
        monkeypatch.setattr(qm_pin.model.pincasadi, name, no_generator)
    _urdf_vehicle.cache_clear()
    veh = Vehicle.from_urdf(generated_vehicle.urdf(), "tool", "tilthex")
    m = veh.pin_model
    data = m.createData()
    worst = 0.0
    for q, v, _, tau in _states(m, 10, SEED + 5):
        pin.framesForwardKinematics(m, data, q)
        oMf = data.oMf[m.getFrameId("tool")]
        R, p = veh.ee_pose(q)
        for got, want in ((veh.fd(q, v, tau), pin.aba(m, data, q, v, tau)),
                          (veh.nle(q, v), pin.nle(m, data, q, v)),
                          (R, oMf.rotation), (p, oMf.translation)):
            worst = max(worst, _rel(np.array(got).reshape(np.shape(want)), want))
        np.testing.assert_allclose(np.array(veh.nle(q, np.zeros(m.nv))).ravel(),
                                   veh.gravity(q), rtol=0, atol=1e-13)
    assert worst < TOL["aba"], worst
    _urdf_vehicle.cache_clear()
