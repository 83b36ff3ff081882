"""Ready-made (vehicle, actuation) pairs: the paper's quadrotor, Borinot, or any URDF + layout.

* ``paper``: the hand-derived model of ``Params`` and the paper's "+" rotors (the default);
* ``borinot``: example-robot-data's Borinot hexarotor flying arm (URDF through
  :mod:`qm_pin.model.multibody`; rotors :func:`qm_pin.model.thrusters.borinot_layout`; URDF effort
  limits);
* :func:`from_files`: a URDF, a thruster TOML (:func:`qm_pin.model.thrusters.layout_from_toml`)
  and an end-effector frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qm_pin.model.params import TABLE_II, Params
from qm_pin.model.pincasadi.vehicles import BORINOT_EE, borinot_urdf
from qm_pin.model.thrusters import borinot_layout, layout_from_toml

from .actuation import ActuationError, ThrusterActuation, actuation_for, paper_actuation
from .vehicle import Vehicle

__all__ = ["VEHICLES", "from_files", "vehicle_named"]

#: The names :func:`vehicle_named` knows.
VEHICLES = ("paper", "borinot")


def vehicle_named(name: str, p: Params = TABLE_II) -> tuple[Vehicle, ThrusterActuation]:
    """(vehicle, actuation) of one of :data:`VEHICLES`."""
    if name == "paper":
        return Vehicle.from_params(p), paper_actuation(p)
    if name == "borinot":
        veh = Vehicle.from_urdf(borinot_urdf(), BORINOT_EE, "Borinot")
        return veh, actuation_for(borinot_layout(), veh)
    raise ValueError(f"unknown vehicle '{name}' (choose {', '.join(VEHICLES)})")


def from_files(urdf: str | Path, thrusters: str | Path, ee_frame: str,
               name: str = "") -> tuple[Vehicle, ThrusterActuation]:
    """(vehicle, actuation) of a URDF, its thruster layout file and end-effector frame."""
    layout = layout_from_toml(thrusters)
    veh = Vehicle.from_urdf(urdf, ee_frame, name or Path(str(urdf)).stem)
    act = actuation_for(layout, veh)
    try:
        act.hover(veh.gravity(np.asarray(veh.q0)))
    except ActuationError as exc:
        raise ActuationError(f"{thrusters}: {exc}") from None
    return veh, act
