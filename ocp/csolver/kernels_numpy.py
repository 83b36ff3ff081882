"""csolver.c in numpy: the condensing and costate loops, for a machine without a C compiler.

:func:`cs_condense` and :func:`cs_costates` take the arguments of their C namesakes in
``ocp/csolver/csolver.c`` (stage-major arrays, column-major matrices, the Riccati stage
block of ``ocp/riccati.c``) and give the same numbers up to rounding
(``tests/test_riccati_numpy.py`` compares both at seeded random data):

    Q += Cx' diag(sig) Cx,  S += Cu' diag(sig) Cx,  R += Cu' diag(sig) Cu,
    qx += Cx' w,  qu += Cu' w                                          (eqs. S1-S2)

(rows whose sig and w are both 0 are skipped, as in the C), and the costates
``pi_{N-1} = piN``, ``pi_{k-1} = gx_k + A_k' pi_k`` with ``ru_k = gu_k + B_k' pi_k``.
:mod:`ocp.csolver.core` chooses this module when no C compiler is found.
"""

from __future__ import annotations

import numpy as np


def _view(a: np.ndarray, *shape: int) -> np.ndarray:
    """``a`` reshaped without a copy (the results are written through these views)."""
    v = a.reshape(shape)
    if not np.may_share_memory(v, a):
        raise ValueError(f"an array of shape {a.shape} cannot be viewed as {shape}")
    return v


def _mat(a: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """(N, rows * cols) column-major blocks as a (N, rows, cols) view."""
    return _view(a, a.shape[0], cols, rows).transpose(0, 2, 1)


def cs_condense(N: int, nx: int, nu: int, m: int, stage: np.ndarray, Ltot: int, offC: int,
                sig: np.ndarray, w: np.ndarray, cond: np.ndarray, L: int) -> None:
    """Add the eliminated rows (Cx, Cu at ``offC`` of each stage row) to ``cond`` in place."""
    st = stage.reshape(N, Ltot)
    c = _view(cond, N, L)
    Cx = _mat(st[:, offC:offC + m * nx], m, nx)
    Cu = _mat(st[:, offC + m * nx:offC + m * (nx + nu)], m, nu)
    sig, w = sig.reshape(N, m), w.reshape(N, m)
    keep = ((sig != 0.0) | (w != 0.0))[:, :, None]
    Cx, Cu = np.where(keep, Cx, 0.0), np.where(keep, Cu, 0.0)
    oQ = nx * nx + nx * nu + nx
    oS, oR = oQ + nx * nx, oQ + nx * nx + nu * nx
    oqx = oR + nu * nu
    sCx = sig[:, :, None] * Cx
    CxT, CuT = Cx.transpose(0, 2, 1), Cu.transpose(0, 2, 1)
    Q = _mat(c[:, oQ:oS], nx, nx)
    S = _mat(c[:, oS:oR], nu, nx)
    R = _mat(c[:, oR:oqx], nu, nu)
    Q += CxT @ sCx
    S += CuT @ sCx
    R += CuT @ (sig[:, :, None] * Cu)
    c[:, oqx:oqx + nx] += (CxT @ w[:, :, None])[:, :, 0]
    c[:, oqx + nx:oqx + nx + nu] += (CuT @ w[:, :, None])[:, :, 0]


def cs_costates(N: int, nx: int, nu: int, stage: np.ndarray, Ltot: int, gx: np.ndarray,
                gu: np.ndarray, piN: np.ndarray, pi: np.ndarray, ru: np.ndarray) -> None:
    """Fill the costates ``pi`` (N x nx) and the control rows ``ru`` (N x nu)."""
    st = stage.reshape(N, Ltot)
    A = _mat(st[:, :nx * nx], nx, nx)
    B = _mat(st[:, nx * nx:nx * nx + nx * nu], nx, nu)
    gx, gu = gx.reshape(N, nx), gu.reshape(N, nu)
    pi, ru = _view(pi, N, nx), _view(ru, N, nu)
    pi[N - 1] = np.ravel(piN)
    for k in range(N - 1, -1, -1):
        ru[k] = gu[k] + B[k].T @ pi[k]
        if k > 0:
            pi[k - 1] = gx[k] + A[k].T @ pi[k]
