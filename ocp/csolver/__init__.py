"""Constrained structured OCP solver (issue 11): a primal-dual interior point on the Riccati
recursion of :mod:`ocp.riccati`, apart from the models.

:mod:`ocp.csolver.core` knows only CasADi Functions and dimensions (:class:`StageOcp`);
:mod:`ocp.csolver.adapter` states today's :class:`ocp.problem.Problem` in that form.
The method and its stopping rule: docs/solver.md.
"""

from .adapter import SOLVER_NAME, solve_csolver, stage_ocp
from .core import (TOL_COMPLEMENTARITY, TOL_FEASIBILITY, TOL_STATIONARITY, CsolverError,
                   Kkt, StageOcp)

__all__ = ["SOLVER_NAME", "TOL_COMPLEMENTARITY", "TOL_FEASIBILITY", "TOL_STATIONARITY",
           "CsolverError", "Kkt", "StageOcp", "solve_csolver", "stage_ocp"]
