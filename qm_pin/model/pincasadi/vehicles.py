"""Where example-robot-data's Borinot flying arm lives (its rotors: :mod:`qm_pin.model.thrusters`).

The OCP's vehicles (the paper's, Borinot, any URDF with a thruster layout) are built by
``ocp.vehicles``.
"""

from __future__ import annotations

from pathlib import Path

from ...infra.errors import ModelError

BORINOT_URDF = "robots/borinot_description/urdf/borinot_flying_arm_2.urdf"
BORINOT_EE = "flying_arm_2__ee"


def borinot_urdf() -> Path:
    """Path of example-robot-data's Borinot flying arm URDF."""
    from ..robot import package_dirs

    for share in package_dirs():
        path = Path(share) / "example-robot-data" / BORINOT_URDF
        if path.is_file():
            return path
    raise ModelError("example-robot-data's Borinot URDF is not installed "
                     "(pip install example-robot-data)")
