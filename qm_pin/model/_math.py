"""Backend-agnostic 3-D algebra: the same code runs on numpy floats and on CasADi SX/MX.

Every model of qm-pin (kinematics, the paper's Newton-Euler model) is written with these
helpers only, so one source gives both the numeric model and the symbolic one from which
CasADi Functions (and their derivatives) are built.  Vectors are 3-element column-like
objects (numpy shape (3,), CasADi 3x1); matrices are 3x3.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)


def is_symbolic(*xs: Any) -> bool:
    """True if any argument is a CasADi object (then CasADi operations are used)."""
    return any(isinstance(x, _CASADI_TYPES) for x in xs)


def sin(x):
    return ca.sin(x) if is_symbolic(x) else np.sin(x)


def cos(x):
    return ca.cos(x) if is_symbolic(x) else np.cos(x)


def sqrt(x):
    return ca.sqrt(x) if is_symbolic(x) else np.sqrt(x)


def vec(*xs):
    """Column vector from scalars."""
    if is_symbolic(*xs):
        return ca.vertcat(*xs)
    return np.array(xs, dtype=float)


def mat(rows):
    """3x3 (or any) matrix from a list of rows of scalars."""
    flat = [x for r in rows for x in r]
    if is_symbolic(*flat):
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def concat(*parts):
    """Stack column vectors (of any length) into one."""
    if is_symbolic(*parts):
        return ca.vertcat(*parts)
    return np.concatenate([np.atleast_1d(np.asarray(p, dtype=float)).ravel() for p in parts])


def mv(A, x):
    """Matrix times vector (or matrix)."""
    if is_symbolic(A, x):
        return ca.mtimes(A, x)
    return A @ x


def T(A):
    """Transpose."""
    return A.T


def cross(a, b):
    if is_symbolic(a, b):
        return ca.cross(a, b)
    return np.cross(a, b)


def dot(a, b):
    if is_symbolic(a, b):
        return ca.dot(a, b)
    return float(np.dot(a, b))


def skew(p):
    """skew(p) x = p x x."""
    return mat([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])


def Rx(a):
    c, s = cos(a), sin(a)
    return mat([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = cos(a), sin(a)
    return mat([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = cos(a), sin(a)
    return mat([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def diag3(a, b, c):
    return mat([[a, 0, 0], [0, b, 0], [0, 0, c]])


def zeros3():
    return np.zeros(3)


def quat_to_R(qx, qy, qz, qw):
    """Rotation matrix of a unit quaternion (Pinocchio/Eigen order x, y, z, w)."""
    return mat([
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
        [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
        [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
    ])


def spd_solve(A, b):
    """x = A^-1 b for a symmetric positive-definite A, by Cholesky A = L L^T.

    For CasADi SX it unrolls the factorisation (no pivoting is needed for SPD matrices):
    about half the operations of CasADi's symbolic QR and ~5x more accurate on the
    ill-conditioned mass matrix of the arm (1e-9 kg m^2 axial rod inertia).
    """
    if not is_symbolic(A, b):
        return np.linalg.solve(A, b)
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    inv = [None] * n  # 1 / L[j][j]: one division per column, multiplications elsewhere
    for j in range(n):
        inv[j] = 1.0 / ca.sqrt(A[j, j] - sum(L[j][k] ** 2 for k in range(j)))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) * inv[j]
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum(L[i][k] * y[k] for k in range(i))) * inv[i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) * inv[i]
    return ca.vertcat(*x)
