"""The KKT certificate of the constrained solver at its current point (docs/solver.md,
"Certificate"; the rule and tolerances of :mod:`ocp.certificate`), and the most violated
constraint in words."""

from __future__ import annotations

import numpy as np

from ..certificate import Kkt
from .data import tmatvec


class Certificate:
    """The certificate of :class:`ocp.csolver.core.Iterate` (mixed in)."""

    def kkt(self, barrier: bool = False) -> tuple[Kkt, float]:
        """(certificate at the current point, barrier-problem error for the mu update)."""
        d, D, N = self.d, self.duals, self.N
        lam, lamN = D.lam, D.lamN
        gx = d.qx + tmatvec(d.Cx, lam) + tmatvec(d.Ex, D.y)
        gu = d.qu + tmatvec(d.Cu, lam) + tmatvec(d.Eu, D.y)
        piN = d.pN + d.CN.T @ lamN + d.EN.T @ D.yN       # costate of the last gap
        ru = self.ru
        self.lib.cs_costates(N, self.ocp.ndx, self.ocp.nu, d.stage, d.stage.shape[1],
                             np.ascontiguousarray(gx), np.ascontiguousarray(gu),
                             np.ascontiguousarray(piN), self.costates, ru)
        stat = float(np.abs(ru).max())
        c_all = np.concatenate([d.c.ravel(), d.cN])
        lam_all = np.concatenate([lam.ravel(), lamN])
        feas = max(float(np.abs(d.f).max(initial=0)), float(np.max(c_all, initial=0)),
                   float(np.abs(d.e).max(initial=0)), float(np.abs(d.eN).max(initial=0)))
        comp = float(np.max(np.abs(lam_all * np.minimum(c_all, 0)), initial=0))
        s_all = np.concatenate([D.s.ravel(), D.sN])
        bar = max(stat, float(np.abs(d.f).max(initial=0)),
                  float(np.abs(c_all + s_all).max(initial=0)),
                  float(np.abs(d.e).max(initial=0)), float(np.abs(d.eN).max(initial=0)),
                  float(np.abs(s_all * lam_all - self.mu).max(initial=0)))
        return Kkt(stat, feas, comp, self.worst_violation()), bar

    def worst_violation(self) -> str:
        d, ocp = self.d, self.ocp
        cands = []
        if d.f.size:
            k, i = np.unravel_index(np.argmax(np.abs(d.f)), d.f.shape)
            cands.append((float(abs(d.f[k, i])), f"dynamics (shooting gap) at knot {k + 1}"))
        if d.nc:
            k, j = np.unravel_index(np.argmax(d.c), d.c.shape)
            cands.append((float(d.c[k, j]), f"{ocp.path_ineq_names[j]} at knot {k}"))
        if d.ncN:
            j = int(np.argmax(d.cN))
            cands.append((float(d.cN[j]), f"{ocp.terminal_ineq_names[j]} at knot {self.N}"))
        if d.ne:
            k, j = np.unravel_index(np.argmax(np.abs(d.e)), d.e.shape)
            cands.append((float(abs(d.e[k, j])), f"{ocp.path_eq_names[j]} at knot {k}"))
        if d.neN:
            j = int(np.argmax(np.abs(d.eN)))
            cands.append((float(abs(d.eN[j])), f"{ocp.terminal_eq_names[j]} at knot {self.N}"))
        if not cands:
            return ""
        v, name = max(cands)
        if v <= 0:
            return ""
        text = f"{name} violated by {v:.3g}"
        if name.startswith("dynamics"):
            bounds = [c for c in cands[1:] if c[0] > 0]
            held = (f"largest bound violation {max(bounds)[1]}, by {max(bounds)[0]:.3g}"
                    if bounds else "every bound held")
            text += (f" ({held}): no motion within the bounds meets the dynamics, e.g. "
                     "thrusts that cannot hold the vehicle up")
        return text
