"""riccati.c in numpy: the same recursion, for a machine without a C compiler.

:func:`gn_riccati` and :func:`gn_stationarity` take the arguments of their C namesakes in
``ocp/riccati.c`` (same stage and terminal layouts, same outputs, ``work`` filled with the
feedback gains K_k, column-major nu x nx, then k_k) and give the same numbers up to rounding
(the C reassociates its sums; ``tests/test_riccati_numpy.py`` compares both at seeded random
data).  The step, with ``mu`` on the diagonal of Q_uu (see :mod:`ocp.gauss_newton`):

    Q_xx = Q + A'PA,  Q_ux = S + B'PA,  Q_uu = R + B'PB + mu I,  h = p + P f,
    K = -Q_uu^-1 Q_ux,  k = -Q_uu^-1 (q_u + B'h),
    P <- sym(Q_xx + Q_ux' K),  p <- q_x + A'h + Q_ux' k,

and the forward pass ``du_k = K_k dx_k + k_k``, ``dx_{k+1} = A_k dx_k + B_k du_k + f_k``
from ``dx_0 = 0``.  :mod:`ocp.riccati` chooses this module when no C compiler is found.
"""

from __future__ import annotations

import numpy as np


def _blocks(stage: np.ndarray, N: int, nx: int, nu: int) -> dict[str, np.ndarray]:
    """Views (N, rows, cols) of the column-major blocks of the stage data."""
    st = np.asarray(stage).reshape(N, -1)
    out, o = {}, 0
    for name, rows, cols in (("A", nx, nx), ("B", nx, nu), ("f", nx, 0), ("Q", nx, nx),
                             ("S", nu, nx), ("R", nu, nu), ("qx", nx, 0), ("qu", nu, 0),
                             ("l", 1, 0)):
        n = rows * max(cols, 1)
        v = st[:, o:o + n]
        out[name] = v if cols == 0 else v.reshape(N, cols, rows).transpose(0, 2, 1)
        o += n
    return out


def gn_riccati(N: int, nx: int, nu: int, stage: np.ndarray, term: np.ndarray, mu: float,
               dX: np.ndarray, dU: np.ndarray, work: np.ndarray) -> int:
    """Fill dX ((N+1) x nx), dU (N x nu) and the gains in ``work``; 0, or k+1 if Q_uu of
    stage k is not positive definite (as ``gn_riccati`` of riccati.c)."""
    b = _blocks(stage, N, nx, nu)
    term = np.asarray(term).ravel()
    P = term[:nx * nx].reshape(nx, nx).T.copy()
    p = term[nx * nx:nx * nx + nx].copy()
    Ks = work[:N * nu * nx].reshape(N, nx, nu)      # K_k', i.e. K_k column-major
    ks = work[N * nu * nx:N * (nu * nx + nu)].reshape(N, nu)
    eye = mu * np.eye(nu)
    for k in range(N - 1, -1, -1):
        A, B, f = b["A"][k], b["B"][k], b["f"][k]
        At = A.T
        PA, PB = P @ A, P @ B
        Qxx = At @ PA + b["Q"][k]
        QxuT = At @ PB + b["S"][k].T                 # Q_ux'
        Quu = B.T @ PB + b["R"][k] + eye
        h = p + P @ f
        Qx = b["qx"][k] + At @ h
        Qu = B.T @ h + b["qu"][k]
        try:
            L = np.linalg.cholesky(Quu)   # positive definite, as riccati.c checks
        except np.linalg.LinAlgError:
            return k + 1
        if not np.all(np.isfinite(L)):   # NaN data: riccati.c's test !(d > 0) fails too
            return k + 1
        sol = np.linalg.solve(Quu, np.column_stack((QxuT.T, Qu)))   # [Q_ux, Q_u]
        Ks[k] = -sol[:, :nx].T                       # K' (nx x nu)
        ks[k] = kk = -sol[:, nx]
        P = Qxx + QxuT @ Ks[k].T
        P = 0.5 * (P + P.T)
        p = Qx + QxuT @ kk
    dX[0] = 0.0
    for k in range(N):
        du = ks[k] + Ks[k].T @ dX[k]
        dU[k] = du
        dX[k + 1] = b["f"][k] + b["A"][k] @ dX[k] + b["B"][k] @ du
    return 0


def gn_stationarity(N: int, nx: int, nu: int, stage: np.ndarray, term: np.ndarray,
                    ru: np.ndarray, pi: np.ndarray) -> None:
    """Costates pi (N x nx: pi_{N-1} = p_N, pi_{k-1} = qx_k + A_k' pi_k) and the control rows
    ru_k = qu_k + B_k' pi_k (N x nu) of the Lagrangian gradient (``gn_stationarity``)."""
    b = _blocks(stage, N, nx, nu)
    term = np.asarray(term).ravel()
    pi[N - 1] = term[nx * nx:nx * nx + nx]
    for k in range(N - 1, -1, -1):
        ru[k] = b["qu"][k] + b["B"][k].T @ pi[k]
        if k > 0:
            pi[k - 1] = b["qx"][k] + b["A"][k].T @ pi[k]
