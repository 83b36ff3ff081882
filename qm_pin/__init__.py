"""qm-pin: the quadrotor manipulation system of Khalifa, Fanni, Ramadan and Abo-Ismail
("Modeling and Control of a New Quadrotor Manipulation System"), on Pinocchio and CasADi.

The public API is ``__all__``: the names below, and the public modules in it (each with its
own ``__all__``)::

    from qm_pin import TABLE_II, Params                 # Table II, the single source of numbers
    from qm_pin import generate_urdf, load_robot        # the URDF and its Pinocchio model
    from qm_pin import cross_validate, errata           # the paper's model against Pinocchio
    from qm_pin import SimConfig, simulate              # the paper's controller in closed loop
    from qm_pin import export_html                      # the viewer's standalone page
    from qm_pin import StudyDefinition, run_study       # studies on Dask
    from qm_pin.model import newton_euler, dynamics     # the paper's hand-derived model

Errors a user can fix are :class:`QmPinError` (its subclasses below).  Trajectory
optimisation and MPC are the package ``ocp``.  Every other module of the package
(``qm_pin.infra.cache``, ``qm_pin.infra.compile``, ``qm_pin.commands``, ...) is internal: it may
change without notice.  Names are imported on first use (``import qm_pin`` stays fast).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .infra.lazy import lazy_exports

from .infra._version import __version__ as __version__

#: Each public name -> the module that defines it (imported on first use).
_HOME = {
    **dict.fromkeys(("Params", "Gains", "PID", "TABLE_II", "TABLE_III"), ".model.params"),
    **dict.fromkeys(("generate_urdf", "write_urdf"), ".model.urdf"),
    **dict.fromkeys(("Robot", "load_robot"), ".model.robot"),
    **dict.fromkeys(("cross_validate", "errata"), ".validation.hand_model"),
    **dict.fromkeys(("SimConfig", "SimResult", "save_results", "simulate", "simulate_batch"),
                    ".sim"),
    **dict.fromkeys(("configuration_html", "export_html", "start_live"), ".viewer"),
    **dict.fromkeys(("StudyDefinition", "load_results", "run_study"), ".studies"),
    **dict.fromkeys(("QmPinError", "InputError", "InputTypeError", "ParameterError",
                     "ModelError", "SimulationError", "InfeasibleReferenceError"), ".infra.errors"),
}
#: Public modules.
_MODULES = ("model", "sim", "studies", "viewer")

__all__ = [
    "Gains", "PID", "Params", "TABLE_II", "TABLE_III",                      # parameters
    "generate_urdf", "write_urdf", "Robot", "load_robot",                   # URDF, Pinocchio
    "cross_validate", "errata",                                             # validation
    "SimConfig", "SimResult", "save_results", "simulate", "simulate_batch",  # simulation
    "configuration_html", "export_html", "start_live",                      # viewer
    "StudyDefinition", "load_results", "run_study",                         # studies
    "QmPinError", "InputError", "InputTypeError", "ParameterError", "ModelError",
    "SimulationError", "InfeasibleReferenceError",                          # errors
    "model", "sim", "studies", "viewer",                                    # public modules
]

if TYPE_CHECKING:  # the same names, for type checkers and readers of the import graph
    from . import model, sim, studies, viewer
    from .infra.errors import (InfeasibleReferenceError, InputError, InputTypeError, ModelError,
                               ParameterError, QmPinError, SimulationError)
    from .model.params import PID, TABLE_II, TABLE_III, Gains, Params
    from .model.robot import Robot, load_robot
    from .sim import SimConfig, SimResult, save_results, simulate, simulate_batch
    from .studies import StudyDefinition, load_results, run_study
    from .model.urdf import generate_urdf, write_urdf
    from .validation.hand_model import cross_validate, errata
    from .viewer import configuration_html, export_html, start_live


__getattr__, __dir__ = lazy_exports(__name__, _HOME, _MODULES, __all__)
