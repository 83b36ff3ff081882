"""The filter line search of the constrained solver (mixed into its iterate).

Fraction-to-the-boundary (tau = 0.995) keeps s, lam > 0; a step is accepted when the trial
point is better than the current one in the constraint violation theta or in the barrier
objective phi and not dominated by the filter,

    theta = sum |f_k|_1 + |c + s|_1 + |e|_1,    phi = J - mu sum log s.
"""

from __future__ import annotations

import numpy as np

_TAU = 0.995
_MIN_ALPHA = 1e-6
_GAMMA = 1e-5            #: filter margin


class FilterSearch:
    """The merit and the backtracking filter search of :class:`ocp.csolver.core.Iterate`."""

    def measures(self, s: np.ndarray, sN: np.ndarray) -> tuple[float, float]:
        """(theta, phi): constraint violation (l1) and barrier objective at the data point."""
        d = self.d
        theta = (d.gap_l1() + np.abs(d.c + s).sum() + np.abs(d.cN + sN).sum()
                 + np.abs(d.e).sum() + np.abs(d.eN).sum())
        phi = d.cost() - self.mu * (np.log(s).sum() + np.log(sN).sum())
        return float(theta), float(phi)

    def acceptable(self, theta: float, phi: float, theta0: float, phi0: float) -> bool:
        """Filter test: better than the current point in theta or phi, and not dominated."""
        if not (np.isfinite(theta) and np.isfinite(phi)):
            return False
        tiny = 1e-13 * max(1.0, abs(phi0))
        if theta > self.theta_max:
            return False
        if not (theta <= (1 - _GAMMA) * theta0 or phi <= phi0 - _GAMMA * theta0 + tiny):
            return False
        return all(theta <= (1 - _GAMMA) * t or phi <= f - _GAMMA * t + tiny
                   for t, f in self.filter)

    @staticmethod
    def _max_step(v: np.ndarray, dv: np.ndarray) -> float:
        neg = dv < 0
        if not np.any(neg):
            return 1.0
        return float(min(1.0, np.min(-_TAU * v[neg] / dv[neg])))

    def line_search(self) -> float:
        """One primal-dual step, filter line search; returns the accepted alpha (0: none)."""
        D = self.duals
        self.d.stage[:], self.d.term[:] = self.snap, self.tsnap
        theta0, phi0 = self.measures(D.s, D.sN)
        if not np.isfinite(self.theta_max):
            self.theta_max = 1e4 * max(1.0, theta0)
        a_p = min(self._max_step(D.s, self.ds), self._max_step(D.sN, self.dsN))
        a_d = min(self._max_step(D.lam, self.dlam), self._max_step(D.lamN, self.dlamN))
        alpha = a_p
        self.last_a_p = a_p
        while alpha >= _MIN_ALPHA:
            self.evaluate(alpha)
            s, sN = D.s + alpha * self.ds, D.sN + alpha * self.dsN
            theta, phi = self.measures(s, sN)
            if self.acceptable(theta, phi, theta0, phi0):
                if phi > phi0 - 1e-12 * abs(phi0):      # not an objective step: remember
                    self.filter.append((theta0, phi0))
                self.X[:], self.U[:] = self.d.Xn, self.d.Un
                D.s, D.sN = s, sN
                D.lam = D.lam + a_d * self.dlam
                D.lamN = D.lamN + a_d * self.dlamN
                D.y = D.y + alpha * self.dy
                D.yN = D.yN + alpha * self.dyN
                self.keep()
                return alpha
            alpha *= 0.5
        self.d.stage[:], self.d.term[:] = self.snap, self.tsnap
        return 0.0
