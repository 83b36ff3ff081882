"""Optimal end-effector trajectories of aerial manipulators (CasADi), and their MPC.

By default the paper's system (quadrotor + 2-link arm) on the foundation's validated model
(:mod:`qm_pin.model.dynamics`); any URDF with a thruster layout through the same Problem and
solvers.  States (q, v), controls the thrusts and the joint torques.  Typical use::

    from ocp import canonical, solve
    sol = solve(canonical())            # "auto" (as qm-pin optimize), or "gn", "csolver",
    print(sol.summary())                # "ipopt", "fatrop"; no file is written

    from ocp import vehicle_named       # or from_files(urdf, thrusters_toml, ee_frame)
    vehicle, actuation = vehicle_named("borinot")
    sol = solve(canonical(vehicle=vehicle, actuation=actuation))

    from ocp import optimize            # solve, check, save the files of qm-pin optimize
    from ocp import run_mpc             # the optimum in closed loop (qm-pin mpc)

The public API is ``__all__``: the names below and the public modules :mod:`ocp.mpc` (MPC in
closed loop on the Pinocchio plant) and :mod:`ocp.vehicles` (ready-made vehicles), each with
its own ``__all__``.  Every other module is internal and may change without notice:
:mod:`ocp.vehicle` (dimensions, dynamics, manifold, frames), :mod:`ocp.actuation`
(thrusters and joint torques), :mod:`ocp.model` (acceleration, hover, discrete steps),
:mod:`ocp.lie` (SE(3) exp map and its inverse), :mod:`ocp.problem` (tasks, costs,
bounds), :mod:`ocp.stage` (the stage layer of every optimiser: step, cost terms, constraint
rows, LQ data), :mod:`ocp.certificate` (the KKT rule), :mod:`ocp.memo` (the bounded cache of
built Functions), :mod:`ocp.costs` (residuals), :mod:`ocp.transcription` (multiple shooting,
collocation), :mod:`ocp.solvers` (the one entry :func:`solve`, IPOPT, fatrop),
:mod:`ocp.gauss_newton` (the fast Riccati solver), :mod:`ocp.csolver` (the constrained
Riccati interior point), :mod:`ocp.results`, :mod:`ocp.run` (what qm-pin optimize runs),
:mod:`ocp.tracking` (the paper's controller on an optimum).  The MPC's names are imported on
first use (they load the plant's Pinocchio model).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from qm_pin.infra.lazy import lazy_exports

from .actuation import ThrusterActuation
from .canonical import PROBLEMS, canonical, demining
from .problem import Bounds, EndEffectorTarget, OcpError, Problem, Weights
from .results import Solution
from .solvers import AUTO, SOLVERS, choose_solver, solve
from .vehicle import Vehicle
from .vehicles import from_files, vehicle_named

#: Names imported on first use -> their module.
_LAZY = {**dict.fromkeys(("MpcConfig", "MpcResult", "MpcWeights", "Noise", "PlantError",
                          "run_mpc"), ".mpc"),
         "Outcome": ".run", "optimize": ".run"}
#: Public modules.
_MODULES = ("mpc", "vehicles")

__all__ = ["AUTO", "PROBLEMS", "SOLVERS", "Bounds", "EndEffectorTarget", "OcpError", "Problem",
           "Solution", "ThrusterActuation", "Vehicle", "Weights", "canonical", "choose_solver",
           "demining", "from_files", "solve", "vehicle_named",
           "Outcome", "optimize",                                             # ocp.run
           "MpcConfig", "MpcResult", "MpcWeights", "Noise", "PlantError", "run_mpc",  # ocp.mpc
           "mpc", "vehicles"]                                                 # public modules

if TYPE_CHECKING:  # the same names, for type checkers and readers of the import graph
    from . import mpc, vehicles
    from .mpc import MpcConfig, MpcResult, MpcWeights, Noise, PlantError, run_mpc
    from .run import Outcome, optimize


__getattr__, __dir__ = lazy_exports(__name__, _LAZY, _MODULES, __all__)
