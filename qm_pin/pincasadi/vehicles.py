"""Ready-made :class:`~qm_pin.pincasadi.reach.Vehicle` hooks: any URDF + layout, the paper's
vehicle on the hand-derived model, and Borinot (example-robot-data).

Every vehicle starts at rest at the world origin, level, joints at zero (``pin.neutral``).
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from ..errors import ModelError
from ..params import TABLE_II, Params
from . import PinFunctions, paper_vehicle_functions, pinocchio_functions
from .reach import Vehicle, vehicle
from .thrusters import ThrusterLayout, borinot_layout, paper_layout

BORINOT_URDF = "robots/borinot_description/urdf/borinot_flying_arm_2.urdf"
BORINOT_EE = "flying_arm_2__ee"


def urdf_vehicle(funcs: PinFunctions, layout: ThrusterLayout, ee_frame: str,
                 torque_max: float | np.ndarray | None = None, name: str = "") -> Vehicle:
    """Vehicle from generated Functions (aba, nle, integrate, frame ``ee_frame``).

    ``torque_max`` (N m per joint) defaults to the URDF's effort limits.
    """
    if ee_frame not in funcs.frames:
        raise ModelError(f"frame '{ee_frame}' was not generated (pass it in frames=...)")
    q = ca.SX.sym("q", funcs.nq)
    ee = ca.Function("ee", [q], [funcs.frames[ee_frame](q)[0]], ["q"], ["p_ee_W"])
    tmax = funcs.model.effortLimit[6:] if torque_max is None else torque_max
    return vehicle(name or f"{layout.name} (Pinocchio-CasADi)", funcs.aba, funcs.nle,
                   funcs.integrate, ee, layout, pin.neutral(funcs.model), tmax)


def hand_model_vehicle(p: Params = TABLE_II, integrate: ca.Function | None = None,
                       torque_max: float = 0.5) -> Vehicle:
    """The paper's vehicle on the hand-derived model: ``qm_pin.dynamics.exact_functions``.

    ``fd`` and ``b`` are the hand model's, the end effector is the paper's DH chain
    (:func:`qm_pin.kinematics.ee_pose_I_from_q`); ``integrate`` (q (+) dq on the free flyer)
    defaults to the generated Pinocchio one.
    """
    from ..dynamics import exact_functions
    from ..kinematics import ee_pose_I_from_q

    f = exact_functions(p)
    q = ca.SX.sym("q", 9)
    ee = ca.Function("ee", [q], [ee_pose_I_from_q(p, q)[1]], ["q"], ["p_ee_W"])
    integ = integrate if integrate is not None else paper_vehicle_functions(p).integrate
    q0 = np.r_[np.zeros(6), 1.0, 0.0, 0.0]
    return vehicle("paper quadrotor (hand-derived model)", f["fd"], f["b"], integ, ee,
                   paper_layout(p), q0, torque_max)


def paper_vehicle(p: Params = TABLE_II, torque_max: float = 0.5) -> Vehicle:
    """The paper's vehicle on Pinocchio's algorithms (its generated URDF, frame 'ee')."""
    return urdf_vehicle(paper_vehicle_functions(p, ("ee",)), paper_layout(p), "ee",
                        torque_max, "paper quadrotor (Pinocchio-CasADi)")


def borinot_urdf() -> Path:
    """Path of example-robot-data's Borinot flying arm URDF."""
    from ..robot import package_dirs

    for share in package_dirs():
        path = Path(share) / "example-robot-data" / BORINOT_URDF
        if path.is_file():
            return path
    raise ModelError("example-robot-data's Borinot URDF is not installed "
                     "(pip install example-robot-data)")


def borinot_vehicle() -> Vehicle:
    """Borinot's hexarotor flying arm (six thrusters, two joints, URDF effort limits)."""
    funcs = pinocchio_functions(borinot_urdf(), "free-flyer", (BORINOT_EE,))
    return urdf_vehicle(funcs, borinot_layout(), BORINOT_EE, None, "Borinot (Pinocchio-CasADi)")
