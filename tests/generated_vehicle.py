"""A vehicle unlike the paper's, written by the tests: a tilted-rotor hexarotor with a 3-joint arm.

Six rotors on a 0.25 m circle, each tilted by +-20 deg about its arm (alternating, so the
thrusts can push sideways), spins alternating; a shoulder (pitch), an elbow (pitch) and a
wrist (roll) carrying the end-effector frame ``tool``.  Masses and inertias are made up but
physical (positive definite, triangle inequality).
"""

from __future__ import annotations

import math

from qm_pin.model.thrusters import Thruster, ThrusterLayout

RADIUS = 0.25       #: m, rotor circle
TILT_DEG = 20.0     #: rotor tilt about its arm
C_F, C_M = 3.0e-5, 4.0e-7


def _link(name: str, mass: float, size: tuple[float, float, float], xyz: str = "0 0 0") -> str:
    a, b, c = size
    ixx, iyy, izz = (mass * (b * b + c * c) / 12, mass * (a * a + c * c) / 12,
                     mass * (a * a + b * b) / 12)
    return (f'<link name="{name}"><inertial><origin xyz="{xyz}"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx:.6g}" iyy="{iyy:.6g}" izz="{izz:.6g}" ixy="0" ixz="0" iyz="0"/>'
            f'</inertial><visual><origin xyz="{xyz}"/><geometry><box size="{a} {b} {c}"/>'
            f'</geometry></visual></link>')


def _joint(name: str, parent: str, child: str, xyz: str, axis: str, kind: str = "revolute"):
    limit = '<limit lower="-3" upper="3" effort="2.0" velocity="10"/>' if kind != "fixed" else ""
    ax = f'<axis xyz="{axis}"/>' if kind != "fixed" else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{xyz}"/>{ax}{limit}</joint>')


def urdf() -> str:
    """URDF text of the vehicle."""
    parts = [_link("base", 1.6, (0.3, 0.3, 0.08)),
             _link("upper", 0.15, (0.05, 0.05, 0.2), "0 0 -0.1"),
             _link("fore", 0.12, (0.05, 0.05, 0.18), "0 0 -0.09"),
             _link("hand", 0.1, (0.12, 0.12, 0.04), "0 0 -0.02"),
             '<link name="tool"/>',
             _joint("shoulder", "base", "upper", "0.05 0 -0.05", "0 1 0"),
             _joint("elbow", "upper", "fore", "0 0 -0.2", "0 1 0"),
             _joint("wrist", "fore", "hand", "0 0 -0.18", "1 0 0"),
             _joint("tool_joint", "hand", "tool", "0 0 -0.05", "0 0 1", "fixed")]
    return '<?xml version="1.0"?><robot name="tilthex">' + "".join(parts) + "</robot>"


def layout(f_max: float = 6.0) -> ThrusterLayout:
    """Six tilted rotors (see module docstring), thrust in [0, f_max] N."""
    out = []
    for j in range(6):
        phi = 2 * math.pi * j / 6
        tilt = math.radians(TILT_DEG) * (1 if j % 2 == 0 else -1)
        radial = (math.cos(phi), math.sin(phi), 0.0)
        tangential = (-math.sin(phi), math.cos(phi))
        axis = (math.sin(tilt) * tangential[0], math.sin(tilt) * tangential[1], math.cos(tilt))
        out.append(Thruster(tuple(RADIUS * c for c in radial), axis, 1 if j % 2 == 0 else -1,
                            C_F, C_M, 0.0, f_max))
    return ThrusterLayout("tilted hexarotor", tuple(out))
