"""The Pinocchio model of the system: the generated URDF on a free-flyer root joint.

Configuration and velocity follow Pinocchio's free-flyer convention (docs/conventions.md):
``q = [x y z qx qy qz qw th1 th2]`` (position of B in I, attitude quaternion), and
``v = [v_B, w_B, dth1, dth2]`` with the base's linear and angular velocity expressed in B.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..infra.checks import read_text
from ..infra.errors import ModelError
from .params import TABLE_II, Params
from .urdf import generate_urdf

NQ, NV = 9, 8
FRAME_NAMES = ("base", "joint1", "joint2", "ee")


def package_dirs() -> list[str]:
    """Folders holding ``example-robot-data`` (for the hector mesh's package:// path).

    example-robot-data 6 ships data only, under ``site-packages/cmeel.prefix/share``.
    """
    dirs = []
    for entry in [Path(pin.__file__).resolve().parents[4], *map(Path, sys.path)]:
        for share in (entry / "share", entry / "cmeel.prefix" / "share"):
            if (share / "example-robot-data").is_dir() and str(share) not in dirs:
                dirs.append(str(share))
    return dirs


@dataclass
class Robot:
    """Pinocchio model (and optional visual geometry) of one vehicle."""

    model: pin.Model
    params: Params
    urdf_xml: str
    visual_model: pin.GeometryModel | None = None

    def data(self) -> pin.Data:
        return self.model.createData()

    def frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise ModelError(f"the model has no frame named '{name}'")
        return self.model.getFrameId(name)


def build_model_from_xml(xml: str, source: str = "URDF") -> pin.Model:
    """Pinocchio model of a URDF text on a free-flyer root (clear error if malformed)."""
    try:
        model = pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "parse error"
        raise ModelError(f"{source}: not a usable URDF ({first})") from None
    return model


def load_robot(p: Params = TABLE_II, with_visuals: bool = False) -> Robot:
    """The Robot generated from the parameter set ``p`` (memoised per parameter set)."""
    return _load_robot_cached(p, with_visuals)


@lru_cache(maxsize=8)
def _load_robot_cached(p: Params, with_visuals: bool) -> Robot:
    xml = generate_urdf(p)
    model = build_model_from_xml(xml, "generated URDF")
    # A URDF carries no gravity: Pinocchio defaults to 9.81, so every model built from a
    # parameter set takes its g here (the one place where Params.g reaches Pinocchio).
    model.gravity = gravity_motion(p)
    visual = None
    if with_visuals:
        visual = build_visual_model(model, xml)
    return Robot(model=model, params=p, urdf_xml=xml, visual_model=visual)


def gravity_motion(p: Params) -> pin.Motion:
    """Gravity of the inertial frame, ``(0, 0, -g)`` (docs/conventions.md), as a Motion."""
    return pin.Motion(np.array([0.0, 0.0, -p.g]), np.zeros(3))


def load_urdf_file(path: str | Path) -> pin.Model:
    """Pinocchio model of a URDF file on a free-flyer root."""
    xml = read_text(Path(path), "URDF", ModelError)
    return build_model_from_xml(xml, str(path))


def build_visual_model(model: pin.Model, xml: str) -> pin.GeometryModel:
    """Visual geometry (hector mesh and cylinders) of the URDF text ``xml``."""
    dirs = package_dirs()
    if not dirs:
        raise ModelError("example-robot-data is not installed: pip install example-robot-data")
    return pin.buildGeomFromUrdfString(model, xml, pin.GeometryType.VISUAL, package_dirs=dirs)


def neutral(robot: Robot) -> np.ndarray:
    """q at the origin, level, arm at home."""
    return pin.neutral(robot.model)


def random_state(robot: Robot, rng: np.random.Generator, max_tilt: float = np.pi,
                 speed: float = 2.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random (q, v, a): uniform attitude (or tilt-limited), joints in [-pi, pi]."""
    q = np.empty(NQ)
    q[:3] = rng.uniform(-1, 1, 3)
    if max_tilt >= np.pi:
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
    else:
        phi, theta = rng.uniform(-max_tilt, max_tilt, 2)
        psi = rng.uniform(-np.pi, np.pi)
        from .kinematics import R_IB_from_euler

        quat = pin.Quaternion(R_IB_from_euler(phi, theta, psi)).coeffs()
    q[3:7] = quat
    q[7:9] = rng.uniform(-np.pi, np.pi, 2)
    v = rng.uniform(-speed, speed, NV)
    a = rng.uniform(-speed, speed, NV)
    return q, v, a
