"""Optimal end-effector trajectories of the quadrotor manipulation system (CasADi).

The whole system (quadrotor + 2-link arm) on the foundation's validated model
(:mod:`qm_pin.dynamics`), states (q, v), controls the four rotor thrusts and the two joint
torques.  Typical use::

    from ocp import canonical, solve
    sol = solve(canonical(), "gn")      # or "ipopt", "fatrop"
    print(sol.summary())

Modules: :mod:`ocp.model` (thrust actuation, hover, discrete steps), :mod:`ocp.lie`
(SE(3) exp map), :mod:`ocp.problem` (tasks, costs, bounds), :mod:`ocp.costs` (residuals),
:mod:`ocp.transcription` (multiple shooting, collocation), :mod:`ocp.solvers` (IPOPT,
fatrop), :mod:`ocp.gauss_newton` (the fast Riccati solver), :mod:`ocp.results`.
"""

from .canonical import PROBLEMS, canonical, demining
from .problem import Bounds, EndEffectorTarget, OcpError, Problem, Weights
from .solvers import SOLVERS, solve

__all__ = ["PROBLEMS", "SOLVERS", "Bounds", "EndEffectorTarget", "OcpError", "Problem",
           "Weights", "canonical", "demining", "solve"]
