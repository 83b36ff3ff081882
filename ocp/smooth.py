"""C4-smooth references from an optimal motion: uniform quintic B-splines (no SciPy).

A channel sampled at knots ``t_k = k h`` (k = 0..N) is represented as

    s(t) = sum_j c_j B5((t - t_0) / h - j + 5),   j = 0..n+4,

with B5 the cardinal quintic B-spline (support [0, 6], C4 continuous), so s has continuous
derivatives up to the 4th (jerk and snap, which the paper's controller feeds forward).
Outside [t_0, t_0 + n h] the spline holds its end value and its derivatives are zero.
"""

from __future__ import annotations

from math import comb, factorial

import numpy as np

DEGREE = 5
MAX_ORDER = 5
#: Basis j is centred at knot j - 2: knot k involves coefficients k .. k + 4.
_SHIFT = 5


def cardinal_bspline(x: np.ndarray, order: int = 0) -> np.ndarray:
    """d^order/dx^order of the cardinal B-spline of degree 5 (support [0, 6])."""
    x = np.asarray(x, dtype=float)
    n = DEGREE + 1
    out = np.zeros_like(x)
    if order > DEGREE:
        return out
    # B_n(x) = 1/(n-1)! sum_i (-1)^i C(n, i) (x - i)_+^(n-1); differentiate termwise.
    p = n - 1 - order
    scale = factorial(n - 1) / factorial(p) / factorial(n - 1)
    for i in range(n + 1):
        term = np.where(x - i > 0, (x - i) ** p, 0.0) if p > 0 else (x - i > 0).astype(float)
        out += (-1) ** i * comb(n, i) * term
    return scale * out * np.where((x >= 0) & (x <= n), 1.0, 0.0)


class SplineChannel:
    """One C4 channel: a quintic B-spline on a uniform grid of spacing h over [t0, t0 + n h].

    Least-squares fit to samples y_k (and rates yd_k, weighted by h) at times t_k, with the
    start value and rate imposed exactly (the simulation starts on the reference).  A grid
    coarser than the samples smooths the corners of piecewise-constant controls, which
    would otherwise give the 3rd and 4th derivatives huge spikes.
    """

    def __init__(self, t_samples: np.ndarray, y: np.ndarray, yd: np.ndarray,
                 intervals: int) -> None:
        t_samples = np.asarray(t_samples, dtype=float)
        self.t0 = float(t_samples[0])
        self.N = int(intervals)
        self.h = (float(t_samples[-1]) - self.t0) / self.N
        A = np.vstack([self._rows(t_samples, 0), self.h * self._rows(t_samples, 1)])
        b = np.concatenate([y, self.h * np.asarray(yd, dtype=float)])
        C = np.vstack([self._rows(t_samples[:1], 0), self._rows(t_samples[:1], 1)])
        d = np.array([y[0], yd[0]], dtype=float)
        M = self.N + DEGREE
        kkt = np.block([[A.T @ A, C.T], [C, np.zeros((2, 2))]])
        sol = np.linalg.solve(kkt, np.concatenate([A.T @ b, d]))
        self.c = sol[:M]

    def _rows(self, t: np.ndarray, order: int) -> np.ndarray:
        u = np.clip((np.atleast_1d(t) - self.t0) / self.h, 0.0, self.N)
        j = np.arange(self.N + DEGREE)
        return cardinal_bspline(u[:, None] - j[None, :] + _SHIFT, order) / self.h ** order

    def derivative(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        """d^order s / dt^order at t; held constant (zero derivatives) outside the span."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        inside = (t >= self.t0) & (t <= self.t0 + self.N * self.h)
        val = self._rows(t, order) @ self.c
        return val if order == 0 else np.where(inside, val, 0.0)
