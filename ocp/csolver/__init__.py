"""Constrained structured OCP solver: a primal-dual interior point on the Riccati recursion of
:mod:`ocp.riccati`, apart from the models.

:mod:`ocp.csolver.core` knows only the CasADi Functions and dimensions of an
:class:`ocp.stage.StageModel`; :mod:`ocp.csolver.adapter` states an :class:`ocp.problem.Problem`
in that form.  The method and its stopping rule (:mod:`ocp.certificate`): docs/solver.md.
"""

from ..certificate import TOL_COMPLEMENTARITY, TOL_FEASIBILITY, TOL_STATIONARITY, Kkt
from ..stage import StageModel
from .adapter import SOLVER_NAME, solve_csolver, stage_ocp
from .data import CsolverError

__all__ = ["SOLVER_NAME", "TOL_COMPLEMENTARITY", "TOL_FEASIBILITY", "TOL_STATIONARITY",
           "CsolverError", "Kkt", "StageModel", "solve_csolver", "stage_ocp"]
