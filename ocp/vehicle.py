"""The vehicle model of the OCP: dimensions, forward dynamics, configuration manifold, frames.

A :class:`Vehicle` is what every transcription and solver reads about the multibody system,
as Crocoddyl's ``StateMultibody`` + ``DifferentialActionModelFreeFwdDynamics`` (its
actuation is separate: :mod:`ocp.actuation`).  Coordinates are Pinocchio's free flyer
(docs/conventions.md): ``q = [p_I (3), quat_IB (x, y, z, w), joints (n_j)]``,
``v = [v_B, w_B, joint rates]``, so ``nq = 7 + n_j`` and ``nv = 6 + n_j`` (one-dof joints
only: revolute or prismatic), and the state x = (q, v) has ``nx = nq + nv`` entries and a
tangent space of ``ndx = 2 nv``.

Two constructors:

* :meth:`Vehicle.from_params` (the default of :class:`ocp.problem.Problem`): the paper's
  hand-derived, validated model (:func:`qm_pin.model.dynamics.exact_functions`, end effector by
  the DH chain of :func:`qm_pin.model.kinematics.ee_pose_I_from_q`);
* :meth:`Vehicle.from_urdf`: any URDF, its Pinocchio model through the project's own
  rigid-body algorithms (:mod:`qm_pin.model.multibody`: the ABA, RNEA and frame kinematics on
  CasADi SX, equal to Pinocchio's; no C++ build).

A URDF vehicle builds its CasADi Functions (``fd``, ``nle``, ``ee_pose``) only when a solver
first reads them (a fraction of a second): its numeric queries at a given configuration
(:meth:`Vehicle.gravity`, :meth:`Vehicle.ee_position` of a numpy ``q``,
:meth:`Vehicle.extent`) run on Pinocchio directly, so a problem is checked, and bad input
refused, before any build.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from qm_pin.infra.errors import ModelError
from qm_pin.model.params import TABLE_II, Params

from . import lie


@dataclass(frozen=True, eq=False)
class Vehicle:
    """A free-flying multibody system with one end-effector frame (see module docstring).

    ``fd(q, v, tau) -> a`` forward dynamics, ``nle(q, v) -> b`` (M a + b = tau),
    ``ee_pose(q) -> (R_I_ee, p_ee_I)``; ``q0`` the start configuration (level, at the
    origin, joints at their neutral value); ``torque_max`` the joints' effort limits (N m).
    ``key`` identifies the model's content (used by the on-disk caches of compiled code).
    """

    name: str
    nq: int
    nv: int
    #: () -> (fd, nle, ee_pose): called once, on the first read of one of the three
    functions: Callable[[], tuple[ca.Function, ca.Function, ca.Function]]
    ee_frame: str
    q0: tuple[float, ...]
    torque_max: tuple[float, ...]
    key: str
    urdf_xml: str = ""
    params: Params | None = None   #: set for the paper's hand-derived model
    #: Pinocchio model of the URDF (numeric queries without building ``functions``)
    pin_model: object | None = None

    def __post_init__(self) -> None:
        if self.nv < lie.BASE_NV or self.nq != self.nv + 1:
            raise ModelError(f"vehicle '{self.name}': the OCP needs a free-flyer root and "
                             f"one-dof joints (nq = nv + 1), got nq = {self.nq}, "
                             f"nv = {self.nv}")

    # ------------------------------------------------------------------ dynamics
    def _built(self) -> tuple[ca.Function, ca.Function, ca.Function]:
        built = self.__dict__.get("_functions_built")
        if built is None:
            built = tuple(self.functions())
            object.__setattr__(self, "_functions_built", built)
        return built

    @property
    def fd(self) -> ca.Function:
        """Forward dynamics ``fd(q, v, tau) -> a``."""
        return self._built()[0]

    @property
    def nle(self) -> ca.Function:
        """Bias forces ``nle(q, v) -> b`` (M a + b = tau)."""
        return self._built()[1]

    @property
    def ee_pose(self) -> ca.Function:
        """End-effector pose ``ee_pose(q) -> (R_I_ee, p_ee_I)``."""
        return self._built()[2]

    # ------------------------------------------------------------------ dimensions
    @property
    def nx(self) -> int:
        return self.nq + self.nv

    @property
    def ndx(self) -> int:
        return 2 * self.nv

    @property
    def n_joints(self) -> int:
        return self.nv - lie.BASE_NV

    @property
    def joint_q(self) -> slice:
        """Slice of the joint angles in q (and in x)."""
        return slice(lie.BASE_NQ, self.nq)

    @property
    def urdf_sha256(self) -> str:
        return hashlib.sha256(self.urdf_xml.encode()).hexdigest() if self.urdf_xml else ""

    # ------------------------------------------------------------------ manifold
    def integrate(self, q, dq):
        """q (+) dq (SE(3) base, Euclidean joints): :func:`ocp.lie.integrate`."""
        return lie.integrate(q, dq)

    def difference(self, q0, q1):
        """q1 (-) q0, the inverse of :meth:`integrate`: :func:`ocp.lie.difference`."""
        return lie.difference(q0, q1)

    def retract(self, x, dx):
        """x (+) dx on the state (q, v) with dx in the tangent space (ndx)."""
        return ca.vertcat(lie.integrate(x[:self.nq], dx[:self.nv]), x[self.nq:] + dx[self.nv:])

    def state_difference(self, x, y):
        """y (-) x on the state (q, v): the inverse of :meth:`retract` (ndx)."""
        return ca.vertcat(lie.difference(x[:self.nq], y[:self.nq]), y[self.nq:] - x[self.nq:])

    def tangent_map(self, x):
        """ndx x nx first-order map of an ambient state change to the tangent at x."""
        return lie.tangent_map(x[:self.nq], self.nv)

    def configuration_rate(self, q, v):
        """dq/dt of the ambient configuration vector (for RK4 and collocation)."""
        return lie.configuration_rate(q, v)

    def neutral_state(self) -> np.ndarray:
        """x = (q0, 0): at rest at the start configuration (nx)."""
        return np.r_[np.asarray(self.q0, dtype=float), np.zeros(self.nv)]

    # ------------------------------------------------------------------ frames
    def ee_position(self, q):
        """p_ee_I(q), m (a numpy q of a URDF vehicle: evaluated by Pinocchio, no build)."""
        if isinstance(q, np.ndarray) and self.pin_model is not None:
            return _pin_frame_position(self.pin_model, self.ee_frame, q)
        return self.ee_pose(q)[1]

    def ee_jacobian(self, q):
        """d p_ee_I / d dq (3 x nv) in the tangent space at q (world-aligned, m per unit)."""
        kind = ca.SX if isinstance(q, ca.SX) else ca.MX
        dq = kind.sym("dq", self.nv)
        p = self.ee_pose(self.integrate(q, dq))[1]
        return ca.substitute(ca.jacobian(p, dq), dq, kind.zeros(self.nv))

    def extent(self) -> tuple[float, float, float]:
        """(m, r_body, r_ee): total mass (kg) and upper bounds (m), over every joint angle, on
        the distance from B's origin of any link's centre of mass and of the end effector
        (sums of the offsets along the kinematic chain of the vehicle's URDF)."""
        return _extent(self.urdf_xml, self.ee_frame)

    def gravity(self, q) -> np.ndarray:
        """Generalised gravity g(q) = nle(q, 0) (nv), N and N m."""
        if self.pin_model is not None:
            return _pin_gravity(self.pin_model, np.asarray(q, dtype=float))
        return np.array(self.nle(q, np.zeros(self.nv))).ravel()

    # ------------------------------------------------------------------ constructors
    @staticmethod
    def from_params(p: Params = TABLE_II) -> "Vehicle":
        """The paper's vehicle on the hand-derived model (cached per Params)."""
        return _paper_vehicle(p)

    @staticmethod
    def from_urdf(urdf: str | Path, ee_frame: str, name: str = "",
                  torque_max=None) -> "Vehicle":
        """Any URDF on a free-flyer root, through :mod:`qm_pin.model.multibody`.

        ``torque_max`` (N m, scalar or per joint) defaults to the URDF's effort limits.
        Raises :class:`~qm_pin.infra.errors.ModelError` naming the file and the frame or joint.
        """
        return _urdf_vehicle(str(urdf), ee_frame, name,
                             None if torque_max is None else tuple(np.ravel(torque_max)))


@lru_cache(maxsize=8)
def _extent(urdf_xml: str, ee_frame: str) -> tuple[float, float, float]:
    import pinocchio as pin

    from qm_pin.model.pincasadi import parse_model

    model = parse_model(urdf_xml, "free-flyer")
    reach = np.zeros(model.njoints)         # bound on |origin of joint j - B's origin|
    for j in range(2, model.njoints):       # joint 1 is the free flyer (B's frame)
        reach[j] = reach[model.parents[j]] + np.linalg.norm(model.jointPlacements[j].translation)
    r_body = max(reach[j] + np.linalg.norm(model.inertias[j].lever)
                 for j in range(1, model.njoints))
    frame = model.frames[model.getFrameId(ee_frame)]
    r_ee = reach[frame.parentJoint] + np.linalg.norm(frame.placement.translation)
    return float(pin.computeTotalMass(model)), float(r_body), float(r_ee)


def _pin_gravity(model, q: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    return np.array(pin.computeGeneralizedGravity(model, model.createData(), q))


def _pin_frame_position(model, frame: str, q: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    data = model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float).ravel())
    return np.array(data.oMf[model.getFrameId(frame)].translation)


#: Joint torque limit of the paper's arm (N m), the OCP's default |tau_i| bound.
PAPER_TORQUE_MAX = 0.5


@lru_cache(maxsize=8)
def _paper_vehicle(p: Params) -> Vehicle:
    from qm_pin.model.dynamics import exact_functions
    from qm_pin.model.kinematics import ee_pose_I_from_q
    from qm_pin.model.robot import load_robot

    f = exact_functions(p)
    nq, nv = f["fd"].size1_in(0), f["fd"].size1_in(1)
    q = ca.SX.sym("q", nq)
    R_I_ee, p_ee_I = ee_pose_I_from_q(p, q)
    ee = ca.Function("ee_pose", [q], [R_I_ee, p_ee_I], ["q"], ["R_I_ee", "p_ee_I"])
    q0 = np.zeros(nq)
    q0[lie.BASE_NQ - 1] = 1.0      # identity quaternion (x, y, z, w)
    functions = (f["fd"], f["b"], ee)
    return Vehicle(name="paper quadrotor", nq=nq, nv=nv, functions=lambda: functions,
                   ee_frame="ee", q0=tuple(q0),
                   torque_max=(PAPER_TORQUE_MAX,) * (nv - lie.BASE_NV),
                   key=f"params:{p!r}", urdf_xml=load_robot(p).urdf_xml, params=p)


@contextlib.contextmanager
def _captured_stderr():
    """Route the process's fd 2 (C++ libraries' messages) to a temp file; yields a function
    returning the captured lines."""
    lines: list[str] = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lambda: lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(tmp.read().decode(errors="replace").splitlines())


@lru_cache(maxsize=8)
def _urdf_vehicle(urdf: str, ee_frame: str, name: str, torque_max) -> Vehicle:
    import pinocchio as pin

    from qm_pin.model.multibody import Multibody
    from qm_pin.model.pincasadi import parse_model, read_urdf

    xml = read_urdf(urdf)
    label = "URDF text" if urdf.lstrip().startswith("<") else urdf
    with _captured_stderr() as said:        # urdfdom prints its reason to fd 2
        try:
            model = parse_model(xml, "free-flyer")
        except ModelError as exc:
            error = exc
        else:
            error = None
    if error is not None:
        reason = next((line.split("Error:", 1)[1].strip() for line in said()
                       if "Error:" in line), "")
        raise ModelError(f"{label}: {error}" + (f": {reason}" if reason else "")) from None
    if not model.existFrame(ee_frame):
        raise ModelError(f"{label}: no frame named '{ee_frame}' (the --ee frame)")
    for j in range(2, model.njoints):
        if model.joints[j].nq != 1 or model.joints[j].nv != 1:
            raise ModelError(f"{label}: joint '{model.names[j]}' is not a one-dof revolute "
                             f"or prismatic joint (the OCP's joints are Euclidean)")
    n_j = model.nv - lie.BASE_NV
    tmax = (np.asarray(model.effortLimit[lie.BASE_NV:], dtype=float) if torque_max is None
            else np.broadcast_to(np.asarray(torque_max, dtype=float), (n_j,)))
    if np.any(~np.isfinite(tmax)) or np.any(tmax <= 0):
        raise ModelError(f"{label}: joint effort limits must be positive and finite, got "
                         f"{tmax.tolist()} N m (pass torque_max)")

    def functions() -> tuple[ca.Function, ca.Function, ca.Function]:
        body = Multibody(model)             # gravity: model.gravity, (0, 0, -9.81) m/s^2
        q, v, tau = (ca.SX.sym(n, k) for n, k in (("q", model.nq), ("v", model.nv),
                                                   ("tau", model.nv)))
        R_I_ee, p_ee_I = body.frame_placement(q, ee_frame)
        return (ca.Function("aba", [q, v, tau], [body.aba(q, v, tau)], ["q", "v", "tau"],
                            ["a"]),
                ca.Function("nle", [q, v], [body.nle(q, v)], ["q", "v"], ["b"]),
                ca.Function("ee_pose", [q], [R_I_ee, p_ee_I], ["q"], ["R_I_ee", "p_ee_I"]))

    sha = hashlib.sha256(xml.encode()).hexdigest()
    return Vehicle(name=name or model.name or Path(urdf).stem, nq=model.nq, nv=model.nv,
                   functions=functions, ee_frame=ee_frame,
                   q0=tuple(pin.neutral(model)), torque_max=tuple(float(t) for t in tmax),
                   key=f"urdf:{sha}:{ee_frame}", urdf_xml=xml, pin_model=model)
