"""MuJoCo as a third engine of ``qm-pin validate`` (``--engine mujoco``).

The MuJoCo model is compiled from the same generated URDF as the Pinocchio model
(:func:`qm_pin.model.urdf.generate_urdf`), with a free joint added on ``base``.  Conventions
reconciled here (docs/conventions.md, section "MuJoCo"):

* ``qpos = [x y z, qw qx qy qz, th1 th2]`` (quaternion scalar first; Pinocchio: last);
* ``qvel = [pdot_I, w_B, dth1, dth2]``: the free joint's linear velocity is the body origin's
  velocity in the world frame, its angular velocity is in the body frame (Pinocchio: both in
  B).  So ``qvel = T v`` with ``T = blockdiag(R_IB, I3, I2)``, generalised forces
  ``qfrc = T tau`` (same power ``qfrc . qvel = tau . v``), ``M_mj = T M T^T``, and
  ``qacc = T a + [R_IB (w_B x v_B), 0]`` (Pinocchio's ``a`` is the component-wise time
  derivative of ``v``);
* URDF import: ``fusestatic`` merges the fixed links (link0 into base, ee into link2),
  visuals discarded (no mesh paths needed); MuJoCo's compiler requires ``A + B >= C`` of a
  body's principal inertia without tolerance, and Table II's ``Iz = Ix + Iy`` rounds to
  8.7e-19 above it, so the base's Iz is lowered to ``Ix + Iy`` (a relative change of 1e-16);
* gravity ``(0, 0, -Params.g)``; contacts and joint limits off (``mjDSBL_CONSTRAINT``): the
  URDF's joint limits at +-pi would otherwise act as constraints; armature 0; joint damping
  from the URDF (``Params.b1, b2``), switched off against Pinocchio (its RNEA/ABA have no
  friction), on against the hand-derived model (its b1, b2 terms) and in the rollout (the
  plant's viscous friction);
* rotors: each thrust ``F_j = b W_j^2`` along +z_B at its rotor position, the drag torque
  and the rotors' gyroscopic moment (eqs. 45-53) summed into one wrench on ``base`` in
  ``xfrc_applied`` (world frame, about the body's centre of mass ``xipos``, which fusing
  link0 moves 0.5 mm below B: along z_B, so for the rotors' z_B forces the moment about it
  equals that about B), set at every RK4 stage through MuJoCo's control callback.

Checks (pass criterion of :func:`qm_pin.validation.comparison.compare`): inverse dynamics
(``mj_inverse``), bias forces (``qfrc_bias``), mass matrix (``mj_fullM``) and forward
dynamics (``mj_forward``'s ``qacc``), each against Pinocchio and the hand-derived model at
the states of :func:`qm_pin.validation.hand_model.draw_states`; a 1 s rollout under the same rotor
speeds and joint torques with MuJoCo's RK4 against :class:`qm_pin.sim.plant.PinocchioPlant` (RK4,
same step).  The two RK4 differ in how they integrate the base pose (MuJoCo on R^3 x SO(3)
with the world-frame velocity, the plant on SE(3) with the body velocity), so the rollout
agrees to the integrators' truncation error, not to round-off: its tolerance is stated apart.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from ..model.actuation import GYRO_SIGNS, ROTOR_POSITIONS_D, YAW_SIGNS, gyroscopic_moment
from .comparison import TOLERANCE, Check, columns, compare
from ..infra.errors import QmPinError
from ..model.params import TABLE_II, Params
from ..model.urdf import generate_urdf
from .hand_model import States, draw_states

#: The ``<mujoco>`` element added to the URDF: compiler options of the import.
COMPILER = ('<mujoco><compiler discardvisual="true" fusestatic="true" '
            'balanceinertia="false" strippath="false" angle="radian"/></mujoco>')
#: Tolerance of the 1 s rollout (largest difference over the samples of position [m],
#: attitude angle [rad], joint angles [rad] and velocities), MuJoCo RK4 vs the Pinocchio RK4
#: plant at 1 ms, absolute:
#: measured 9.6e-8 (``python -m qm_pin.cli validate --engine mujoco``), a truncation-error
#: difference of the two RK4 (it scales as dt^2: 3.8e-7 at 2 ms, 2.4e-8 at 0.5 ms).
ROLLOUT_TOLERANCE = 2e-7
#: Allowed |order - 2| of that difference (measured order 2.00).
ORDER_TOLERANCE = 0.2
ROLLOUT_DT = 1e-3
ROLLOUT_T = 1.0


def require_mujoco():
    """The ``mujoco`` module, or a one-line QmPinError saying how to install it."""
    try:
        import mujoco
    except ImportError:
        raise QmPinError("the MuJoCo engine needs the mujoco package: "
                         "pip install 'qm-pin[mujoco]' (or pip install mujoco)") from None
    return mujoco


# ------------------------------------------------------------------------------ model
def mujoco_urdf(params: Params = TABLE_II) -> str:
    """The generated URDF with the ``<mujoco>`` compiler element MuJoCo's importer reads."""
    xml = generate_urdf(params)
    head = '<robot name="qm_pin">'
    if head not in xml:  # pragma: no cover - generate_urdf's own output
        raise QmPinError("generated URDF has no <robot name=\"qm_pin\"> element")
    return xml.replace(head, head + "\n  " + COMPILER, 1)


@dataclass
class MjRobot:
    """A compiled MuJoCo model of one parameter set and the id of its base body."""

    model: Any
    params: Params
    base_id: int

    def data(self):
        return require_mujoco().MjData(self.model)


def build_model(params: Params = TABLE_II, dt: float = ROLLOUT_DT) -> MjRobot:
    """MuJoCo model of the generated URDF on a free joint (conventions: module docstring)."""
    mujoco = require_mujoco()
    try:
        spec = mujoco.MjSpec.from_string(mujoco_urdf(params))
    except ValueError as exc:
        raise QmPinError(f"MuJoCo cannot import the generated URDF: "
                         f"{str(exc).splitlines()[0]}") from None
    base = spec.body("base")
    I_B = np.array(base.fullinertia[:3], float)  # the URDF's diagonal inertia of the base
    if np.any(np.array(base.fullinertia[3:]) != 0.0):  # pragma: no cover - diagonal by design
        raise QmPinError("the base's URDF inertia is not diagonal")
    I_B[2] = min(I_B[2], I_B[0] + I_B[1])  # MuJoCo's A + B >= C has no tolerance
    base.fullinertia = [np.nan] * 6
    base.inertia = I_B
    base.iquat = [1.0, 0.0, 0.0, 0.0]
    base.add_freejoint()
    spec.option.gravity = [0.0, 0.0, -params.g]
    spec.option.timestep = dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    m = spec.compile()
    if m.nq != 9 or m.nv != 8 or np.any(m.dof_armature != 0.0):  # pragma: no cover
        raise QmPinError(f"unexpected MuJoCo model: nq={m.nq}, nv={m.nv}")
    return MjRobot(m, params, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base"))


# ------------------------------------------------------------------------ conventions
def qpos_from_q(q: np.ndarray) -> np.ndarray:
    """Pinocchio q = [p, qx qy qz qw, th] -> MuJoCo qpos = [p, qw qx qy qz, th]."""
    return np.concatenate([q[:3], [q[6]], q[3:6], q[7:]])


def q_from_qpos(qpos: np.ndarray) -> np.ndarray:
    """MuJoCo qpos -> Pinocchio q (inverse of :func:`qpos_from_q`)."""
    return np.concatenate([qpos[:3], qpos[4:7], [qpos[3]], qpos[7:]])


def velocity_map(q: np.ndarray) -> np.ndarray:
    """T (8 x 8) with qvel = T v: blockdiag(R_IB, I3, I2)."""
    T = np.eye(8)
    T[:3, :3] = pin.Quaternion(*np.roll(q[3:7], 1)).toRotationMatrix()  # (w, x, y, z) order
    return T


def qacc_from_a(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """MuJoCo qacc of Pinocchio's a: p_ddot_I = R_IB (a_lin + w_B x v_B), the rest as is."""
    T = velocity_map(q)
    return T @ a + np.concatenate([T[:3, :3] @ np.cross(v[3:6], v[:3]), np.zeros(5)])


def a_from_qacc(q: np.ndarray, v: np.ndarray, qacc: np.ndarray) -> np.ndarray:
    """Pinocchio's a of MuJoCo's qacc (inverse of :func:`qacc_from_a`)."""
    R_IB = velocity_map(q)[:3, :3]
    a = qacc.copy()
    a[:3] = R_IB.T @ qacc[:3] - np.cross(v[3:6], v[:3])
    return a


def set_state(robot: MjRobot, d, q: np.ndarray, v: np.ndarray) -> None:
    """Write Pinocchio's (q, v) into MuJoCo's qpos, qvel."""
    d.qpos[:] = qpos_from_q(q)
    d.qvel[:] = velocity_map(q) @ v


# ----------------------------------------------------------------------------- checks
def mujoco_quantities(robot: MjRobot, s: States, damping: bool = False
                      ) -> dict[str, np.ndarray]:
    """ID, bias forces, M and FD of MuJoCo at the states, in Pinocchio's coordinates.

    tau = T^T qfrc_inverse; b = T^T (M_mj [R (w x v_B), 0] + qfrc_bias - qfrc_passive) (the
    Coriolis part of the change of velocity coordinates); M = T^T M_mj T; a from qacc.
    ``damping``: the URDF's joint damping (Params.b1, b2) on, as in the hand-derived model's
    friction terms, or off, as in Pinocchio's RNEA/ABA.
    """
    mujoco = require_mujoco()
    m = robot.model
    saved = m.opt.disableflags
    if not damping:
        m.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_DAMPER)
    d = robot.data()
    out: dict[str, list] = {k: [] for k in ("id", "b", "M", "fd")}
    M_mj = np.zeros((8, 8))
    try:
        for q, v, a, tau in zip(s.q, s.v, s.a, s.tau):
            T = velocity_map(q)
            set_state(robot, d, q, v)
            d.qacc[:] = qacc_from_a(q, v, a)
            mujoco.mj_inverse(m, d)
            out["id"].append(T.T @ d.qfrc_inverse)
            mujoco.mj_fullM(m, d, M_mj)
            out["M"].append(T.T @ M_mj @ T)
            coriolis = qacc_from_a(q, v, np.zeros(8))
            out["b"].append(T.T @ (M_mj @ coriolis + d.qfrc_bias - d.qfrc_passive))
            d.qfrc_applied[:] = T @ tau
            mujoco.mj_forward(m, d)
            out["fd"].append(a_from_qacc(q, v, d.qacc))
            d.qfrc_applied[:] = 0.0
    finally:
        m.opt.disableflags = saved
    return {k: np.array(val) for k, val in out.items()}


def algebraic_checks(params: Params, s: States, robot: MjRobot | None = None) -> list[Check]:
    """MuJoCo's ID, bias, M and FD against Pinocchio and the hand-derived model."""
    from ..model.dynamics import exact_functions

    robot = robot or build_model(params)
    mj = mujoco_quantities(robot, s)
    mj_friction = mujoco_quantities(robot, s, damping=True)  # = mj when b1 = b2 = 0
    model = pin.buildModelFromXML(generate_urdf(params), pin.JointModelFreeFlyer())
    data = model.createData()
    ref: dict[str, list] = {k: [] for k in mj}
    for q, v, a, tau in zip(s.q, s.v, s.a, s.tau):
        ref["id"].append(pin.rnea(model, data, q, v, a).copy())
        ref["b"].append(pin.nle(model, data, q, v).copy())
        M = pin.crba(model, data, q)
        ref["M"].append(np.triu(M) + np.triu(M, 1).T)
        ref["fd"].append(pin.aba(model, data, q, v, tau).copy())
    F, n = exact_functions(params), len(s.q)
    hand = {"id": columns(F["id"], s.q, s.v, s.a), "b": columns(F["b"], s.q, s.v),
            "M": columns(F["M"], s.q).reshape(n, 8, 8).transpose(0, 2, 1),
            "fd": columns(F["fd"], s.q, s.v, s.tau)}
    names = {"id": ("mj_inverse: inverse dynamics", "N, N m"),
             "b": ("qfrc_bias: bias forces", "N, N m"),
             "M": ("mj_fullM: mass matrix", "kg, kg m, kg m^2"),
             "fd": ("mj_forward: forward dynamics", "m/s^2, rad/s^2")}
    checks = []
    for k, (label, unit) in names.items():
        checks.append(compare(f"{label} vs pinocchio", mj[k], np.array(ref[k]), unit))
        checks.append(compare(f"{label} vs hand model", mj_friction[k], hand[k], unit))
    return checks


# ---------------------------------------------------------------------------- rollout
def rotor_wrench_I(params: Params, R_IB: np.ndarray, c_B: np.ndarray, w_B: np.ndarray,
                   W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Force and moment (world frame, moment about the base's CoM c_B) of the four rotors.

    Summed rotor by rotor: thrust b W_j^2 along +z_B at d ROTOR_POSITIONS_D[j], drag torque
    sign_j Kd W_j^2 about z_B (eq. 52), plus the gyroscopic moment (eqs. 45-46, 53).
    """
    f_B, n_B = np.zeros(3), np.zeros(3)
    for r_d, sign, Wj in zip(ROTOR_POSITIONS_D, YAW_SIGNS, W):
        F_j = np.array([0.0, 0.0, params.b * Wj * Wj])
        f_B += F_j
        n_B += np.cross(params.d * np.array(r_d) - c_B, F_j)
        n_B[2] += sign * params.Kd * Wj * Wj
    n_B += np.asarray(gyroscopic_moment(params, w_B, sum(s * w for s, w in zip(GYRO_SIGNS, W))),
                      float).ravel()
    return R_IB @ f_B, R_IB @ n_B


#: Start of the rollout: level, yawed 0.3 rad, arm bent (th1, th2 = 0.3, -0.4 rad).
ROLLOUT_Q0 = np.array([0.1, -0.2, 1.0, 0.0, 0.0, np.sin(0.15), np.cos(0.15), 0.3, -0.4])
#: Initial velocity (v_B, w_B, dth), m/s and rad/s.
ROLLOUT_V0 = np.array([0.2, -0.1, 0.05, 0.03, -0.02, 0.1, 0.2, -0.1])


def rollout_inputs(params: Params, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotor speeds (rad/s) and joint torques (N m) of the rollout at time t: the static
    trim of ``ROLLOUT_Q0`` (inverse dynamics at rest, mixer eq. 55) with the rotor speeds
    modulated by 0.5 % and the joint torques by 5 mN m, so the vehicle tilts, turns and
    moves its arm."""
    from ..model import newton_euler as NE
    from ..model.actuation import speeds_squared_from_wrench

    trim = NE.inverse_dynamics_exact(params, ROLLOUT_Q0, np.zeros(8), np.zeros(8))
    W_trim = np.sqrt(speeds_squared_from_wrench(params, trim[2], trim[3:6]))
    k = np.arange(4)
    W = W_trim * (1.0 + 0.005 * np.sin(2 * np.pi * (0.7 + 0.3 * k) * t + k))
    tau_joint = trim[6:] + 0.005 * np.array([np.sin(2 * np.pi * t), np.cos(3 * np.pi * t)])
    return W, tau_joint


def rollout(params: Params = TABLE_II, t_final: float = ROLLOUT_T, dt: float = ROLLOUT_DT,
            robot: MjRobot | None = None) -> dict[str, np.ndarray]:
    """MuJoCo RK4 and the Pinocchio RK4 plant from the same state under the same inputs
    (held over each step), returning both trajectories of (q, v) in Pinocchio's terms."""
    mujoco = require_mujoco()
    from ..sim.plant import PinocchioPlant

    robot = robot if robot is not None and robot.model.opt.timestep == dt \
        else build_model(params, dt)
    m, d, base = robot.model, robot.data(), robot.base_id
    plant = PinocchioPlant(params)
    q0, v0 = ROLLOUT_Q0, ROLLOUT_V0
    steps = int(round(t_final / dt))
    held = {"W": np.zeros(4)}
    calls = [0]

    def control(m_, d_) -> None:  # every RK4 stage: wrench of the current stage state
        calls[0] += 1
        R_IB = d_.xmat[base].reshape(3, 3)
        c_B = R_IB.T @ (d_.xipos[base] - d_.xpos[base])
        f_I, n_I = rotor_wrench_I(params, R_IB, c_B, d_.qvel[3:6], held["W"])
        d_.xfrc_applied[base, :3], d_.xfrc_applied[base, 3:] = f_I, n_I

    q, v = q0.copy(), v0.copy()
    set_state(robot, d, q0, v0)
    traj = {k: np.zeros((steps + 1, n)) for k, n in (("q_mj", 9), ("v_mj", 8), ("q_pin", 9),
                                                      ("v_pin", 8))}
    traj["q_mj"][0], traj["q_pin"][0], traj["v_mj"][0], traj["v_pin"][0] = q0, q0, v0, v0
    previous = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(control)
    try:
        for k in range(steps):
            W, tau_joint = rollout_inputs(params, k * dt)
            held["W"] = W
            d.qfrc_applied[6:] = tau_joint
            mujoco.mj_step(m, d)
            q, v, _ = plant.step(q, v, np.zeros(0), W, tau_joint, dt)
            qm = q_from_qpos(d.qpos)
            traj["q_mj"][k + 1] = qm
            traj["v_mj"][k + 1] = velocity_map(qm).T @ d.qvel
            traj["q_pin"][k + 1], traj["v_pin"][k + 1] = q, v
    finally:
        mujoco.set_mjcb_control(previous)
    traj["t"] = np.arange(steps + 1) * dt
    traj["callback_calls"] = np.array(calls[0])
    return traj


def rollout_error(traj: dict[str, np.ndarray]) -> np.ndarray:
    """Per sample: max of |position| (m), attitude angle (rad), |joints|, |v| differences."""
    err = []
    for qm, qp, vm, vp in zip(traj["q_mj"], traj["q_pin"], traj["v_mj"], traj["v_pin"]):
        Rm = pin.Quaternion(qm[3:7]).toRotationMatrix()
        Rp = pin.Quaternion(qp[3:7]).toRotationMatrix()
        att = np.linalg.norm(pin.log3(Rm.T @ Rp))
        err.append(max(np.max(np.abs(qm[:3] - qp[:3])), att, np.max(np.abs(qm[7:] - qp[7:])),
                       np.max(np.abs(vm - vp))))
    return np.array(err)


def rollout_check(params: Params, robot: MjRobot | None = None) -> tuple[list[Check], dict]:
    """The rollout at ROLLOUT_DT against ROLLOUT_TOLERANCE, and the order of the difference:
    the rollout at 2 ROLLOUT_DT must differ 2^2 times more (both integrate the same ODE; a
    mismatch of physics would not shrink with the step)."""
    runs = {}
    for dt in (ROLLOUT_DT, 2 * ROLLOUT_DT):
        traj = rollout(params, dt=dt, robot=robot if dt == ROLLOUT_DT else None)
        runs[dt] = (traj, float(rollout_error(traj).max()))
    traj, err = runs[ROLLOUT_DT]
    order = float(np.log2(runs[2 * ROLLOUT_DT][1] / err)) if err > 0 else float("inf")
    scale = max(1.0, float(np.max(np.abs(traj["v_pin"]))))
    unit = "m, rad, m/s, rad/s"
    checks = [
        Check(f"rollout {ROLLOUT_T:g} s: MuJoCo RK4 vs Pinocchio RK4 plant (dt "
              f"{ROLLOUT_DT * 1e3:g} ms)", err, err / scale, ROLLOUT_TOLERANCE,
              bool(np.isfinite(err) and err <= ROLLOUT_TOLERANCE), unit),
        Check(f"rollout: order of the difference in dt (dt {2 * ROLLOUT_DT * 1e3:g} ms vs "
              f"{ROLLOUT_DT * 1e3:g} ms), |order - 2|", abs(order - 2.0), abs(order - 2.0) / 2.0,
              ORDER_TOLERANCE, bool(abs(order - 2.0) <= ORDER_TOLERANCE), ""),
    ]
    excursion = float(np.max(np.linalg.norm(traj["q_pin"][:, :3] - traj["q_pin"][0, :3],
                                            axis=1)))
    return checks, {"position_excursion_m": excursion, "order": order,
                    "error_2dt": runs[2 * ROLLOUT_DT][1],
                    "max_speed": float(np.max(np.abs(traj["v_pin"])))}


# ----------------------------------------------------------------------------- report
def run(samples: int = 1000, seed: int = 0, params: Params = TABLE_II) -> dict[str, Any]:
    """Checks as a JSON-ready dictionary (same layout as
    :func:`qm_pin.validation.hand_model.run`)."""
    mujoco = require_mujoco()
    t0 = time.perf_counter()
    robot = build_model(params)
    s = draw_states(samples, seed, params)
    checks = algebraic_checks(params, s, robot)
    t1 = time.perf_counter()
    roll, detail = rollout_check(params, robot)
    checks += roll
    t2 = time.perf_counter()
    return {"engine": "mujoco", "mujoco_version": mujoco.__version__, "samples": samples,
            "seed": seed, "checks": [asdict(c) for c in checks], "rollout": detail,
            "timing_s": {"checks": t1 - t0, "rollout": t2 - t1},
            "passed": all(c.passed for c in checks)}


def format_report(report: dict[str, Any]) -> str:
    """Readable table of the checks."""
    from .hand_model import format_checks

    lines = [f"Cross-validation: MuJoCo {report['mujoco_version']} vs Pinocchio and the "
             f"hand-derived model ({report['samples']} random states, seed {report['seed']}; "
             f"tolerance {TOLERANCE:.0e})", ""]
    lines += format_checks(report["checks"])
    r, t = report["rollout"], report["timing_s"]
    status = "PASS" if report["passed"] else "FAIL"
    lines += ["", f"rollout: the vehicle moves {r['position_excursion_m']:.3f} m, speeds up to "
              f"{r['max_speed']:.2f} (m/s, rad/s); the engines differ by {r['error_2dt']:.2e} "
              f"at twice the step: order {r['order']:.2f} in dt (RK4 on R^3 x SO(3) vs SE(3))",
              f"{status}: MuJoCo within tolerance (checks {t['checks']:.2f} s, rollout "
              f"{t['rollout']:.2f} s)"]
    return "\n".join(lines)
