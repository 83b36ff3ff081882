"""The model layer: parameters (Table II), the URDF and its Pinocchio model, kinematics,
the hand-derived dynamics, rigid-body algorithms, thrusters and actuation, the free-flyer Lie
group, and the Pinocchio-CasADi generator.  It imports only :mod:`qm_pin.infra`.

Public modules (``__all__``): :mod:`qm_pin.model.newton_euler` (the paper's hand-derived
model, on numpy or CasADi) and :mod:`qm_pin.model.dynamics` (its CasADi Functions); the
parameters, the URDF and the Pinocchio model are reached from :mod:`qm_pin` (``Params``,
``generate_urdf``, ``load_robot``).  The other modules are internal.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..infra.lazy import lazy_exports

#: Public modules (imported on first use).
_MODULES = ("dynamics", "newton_euler")

__all__ = ["dynamics", "newton_euler"]

if TYPE_CHECKING:  # the same names, for type checkers and readers of the import graph
    from . import dynamics, newton_euler


__getattr__, __dir__ = lazy_exports(__name__, {}, _MODULES, __all__)
