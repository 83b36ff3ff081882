"""Optimal end-effector trajectories of aerial manipulators (CasADi).

By default the paper's system (quadrotor + 2-link arm) on the foundation's validated model
(:mod:`qm_pin.dynamics`); any URDF with a thruster layout through the same Problem and
solvers.  States (q, v), controls the thrusts and the joint torques.  Typical use::

    from ocp import canonical, solve
    sol = solve(canonical(), "gn")      # or "ipopt", "fatrop"
    print(sol.summary())

    from ocp.vehicles import vehicle_named   # or from_files(urdf, thrusters_toml, ee_frame)
    vehicle, actuation = vehicle_named("borinot")
    sol = solve(canonical(vehicle=vehicle, actuation=actuation), "ipopt")

Modules: :mod:`ocp.vehicle` (dimensions, dynamics, manifold, frames), :mod:`ocp.actuation`
(thrusters and joint torques), :mod:`ocp.vehicles` (ready-made pairs), :mod:`ocp.model`
(acceleration, hover, discrete steps), :mod:`ocp.lie` (SE(3) exp map, from
:mod:`qm_pin.lie`), :mod:`ocp.problem` (tasks, costs, bounds), :mod:`ocp.costs` (residuals),
:mod:`ocp.transcription` (multiple shooting, collocation), :mod:`ocp.solvers` (IPOPT,
fatrop), :mod:`ocp.gauss_newton` (the fast Riccati solver), :mod:`ocp.results`.
"""

from .actuation import ThrusterActuation
from .canonical import PROBLEMS, canonical, demining
from .problem import Bounds, EndEffectorTarget, OcpError, Problem, Weights
from .solvers import SOLVERS, solve
from .vehicle import Vehicle

__all__ = ["PROBLEMS", "SOLVERS", "Bounds", "EndEffectorTarget", "OcpError", "Problem",
           "ThrusterActuation", "Vehicle", "Weights", "canonical", "demining", "solve"]
