"""Thruster layouts now live in :mod:`qm_pin.thrusters` (one home); names kept here."""

from ..thrusters import (BORINOT_C_F, BORINOT_MOMENT_CONSTANT, BORINOT_ROTORS, BORINOT_W_MAX,
                         Thruster, ThrusterLayout, allocation_matrix, borinot_layout,
                         layout_from_toml, paper_layout, rotor_speeds)

__all__ = ["BORINOT_C_F", "BORINOT_MOMENT_CONSTANT", "BORINOT_ROTORS", "BORINOT_W_MAX",
           "Thruster", "ThrusterLayout", "allocation_matrix", "borinot_layout",
           "layout_from_toml", "paper_layout", "rotor_speeds"]
