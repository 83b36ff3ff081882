"""The KKT certificate of every optimiser on the stage layer (docs/solver.md, "Certificate").

A point is certified when its first-order optimality residuals are all below the documented
tolerances: the stationarity of the Lagrangian in the controls (with the costates that zero
its state rows and the multipliers of the bounds), the primal feasibility (shooting gaps in
tangent units, constraint violations in SI units) and the complementarity of the
inequalities.  ``gn``, ``csolver`` and the benchmarks use this one rule.
"""

from __future__ import annotations

from dataclasses import dataclass

TOL_STATIONARITY = 1e-6     #: max |grad_u L| (cost units per control unit)
TOL_FEASIBILITY = 1e-8      #: max of gaps (tangent units), c_+ and |e| (SI units)
TOL_COMPLEMENTARITY = 1e-8  #: max |lam_i c_i|


@dataclass
class Kkt:
    """First-order optimality residuals at a point."""

    stationarity: float
    feasibility: float
    complementarity: float
    worst: str = ""                     #: the most violated constraint, in words

    def ok(self) -> bool:
        return (self.stationarity <= TOL_STATIONARITY and self.feasibility <= TOL_FEASIBILITY
                and self.complementarity <= TOL_COMPLEMENTARITY)

    def as_dict(self) -> dict:
        return {"stationarity": self.stationarity, "primal_feasibility": self.feasibility,
                "complementarity": self.complementarity,
                "tolerances": {"stationarity": TOL_STATIONARITY,
                               "primal_feasibility": TOL_FEASIBILITY,
                               "complementarity": TOL_COMPLEMENTARITY}}
