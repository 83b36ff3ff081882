"""The problem data of the constrained solver: its result, its errors and the zero-copy
buffers of the compiled trial Function with views of every block (column-major matrices,
the layout of :func:`ocp.stage.lq_function`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from qm_pin.infra.errors import QmPinError

from ..certificate import Kkt
from ..riccati import stage_length
from ..stage import StageModel


class CsolverError(QmPinError):
    """The constrained solver cannot be set up for a problem (bad dimensions or Functions)."""



@dataclass
class CsolverResult:
    X: np.ndarray
    U: np.ndarray
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    cost: float
    kkt: Kkt
    lam: np.ndarray                 #: (N, nc) path inequality multipliers
    lam_N: np.ndarray               #: (ncN,)
    y: np.ndarray                   #: (N, ne)
    y_N: np.ndarray                 #: (neN,)
    c: np.ndarray                   #: (N, nc) path inequality values at X, U
    c_N: np.ndarray
    history: list = field(default_factory=list)

    def active_multipliers(self, ocp: StageModel, tol: float = 1e-6) -> dict[str, dict]:
        """{row name: {'knots': [...], 'max_multiplier': m}} of the active inequality rows."""
        out: dict[str, dict] = {}
        for j, name in enumerate(ocp.path_ineq_names):
            act = np.nonzero(self.c[:, j] > -tol)[0]
            if act.size:
                out[name] = {"knots": [int(k) for k in act],
                             "max_multiplier": float(self.lam[act, j].max())}
        for j, name in enumerate(ocp.terminal_ineq_names):
            if self.c_N[j] > -tol:
                out.setdefault(name, {"knots": [], "max_multiplier": 0.0})
                out[name]["knots"].append(len(self.c))
                out[name]["max_multiplier"] = max(out[name]["max_multiplier"],
                                                   float(self.lam_N[j]))
        for j, name in enumerate(ocp.terminal_eq_names):
            out[name] = {"knots": [len(self.c)], "max_multiplier": float(abs(self.y_N[j]))}
        for j, name in enumerate(ocp.path_eq_names):
            out[name] = {"knots": list(range(len(self.c))),
                         "max_multiplier": float(np.abs(self.y[:, j]).max(initial=0.0))}
        return out


def matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, m, n) @ (N, n) -> (N, m), stage by stage."""
    return np.matmul(M, v[:, :, None])[:, :, 0]


def tmatvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, m, n)' @ (N, m) -> (N, n), stage by stage."""
    return np.matmul(v[:, None, :], M)[:, 0, :]


class Data:
    """Zero-copy buffers of the compiled trial Function and views of its blocks."""

    def __init__(self, f: ca.Function, ocp: StageModel, N: int, n_p: int, n_pN: int) -> None:
        nx, ndx, nu = ocp.nx, ocp.ndx, ocp.nu
        nc, ne = ocp.size_out("path_ineq"), ocp.size_out("path_eq")
        ncN, neN = ocp.size_out("terminal_ineq"), ocp.size_out("terminal_eq")
        self.nc, self.ne, self.ncN, self.neN = nc, ne, ncN, neN
        L = stage_length(ndx, nu)
        Lc = nc * (1 + ndx + nu) + ne * (1 + ndx + nu)
        Lt = ndx * ndx + ndx + 1 + ncN * (1 + ndx) + neN * (1 + ndx)
        self.L = L
        self.X, self.U = np.zeros((N + 1, nx)), np.zeros((N, nu))
        self.dX, self.dU = np.zeros((N + 1, ndx)), np.zeros((N, nu))
        self.alpha = np.zeros(1)
        self.P, self.PN = np.zeros((N, n_p)), np.zeros(n_pN)
        self.LAM, self.Y = np.zeros((N, nc)), np.zeros((N, ne))
        self.LAMN, self.YN = np.zeros(ncN), np.zeros(neN)
        self.PI, self.WC = np.zeros((N, ndx)), np.zeros(1)
        self.K, self.FG = np.zeros((N, nu * ndx)), np.zeros((N, ndx))
        self.RL = np.zeros(1)           #: forward pass: 1 linear, 0 closed loop
        self.Xn, self.Un = np.zeros((N + 1, nx)), np.zeros((N, nu))
        self.stage = np.zeros((N, L + Lc))
        self.term = np.zeros(Lt)
        self._buf, self._eval = f.buffer()
        for i, a in enumerate([self.X, self.U, self.dX, self.dU, self.alpha, self.P, self.PN,
                               self.LAM, self.Y, self.LAMN, self.YN, self.PI, self.WC, self.K,
                               self.FG, self.RL]):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate([self.Xn, self.Un, self.stage, self.term]):
            self._buf.set_res(i, memoryview(a))
        # views into the stage block (column-major matrices)
        s = self.stage
        o = 0

        def take(rows, cols=None):
            """Next block: a (N, rows) vector view, or a (N, rows, cols) matrix view."""
            nonlocal o
            n = rows * (cols or 1)
            v = s[:, o:o + n]
            o += n
            return v if cols is None else v.reshape(N, cols, rows).transpose(0, 2, 1)
        self.A, self.B, self.f = take(ndx, ndx), take(ndx, nu), take(ndx)
        self.Q, self.S, self.R = take(ndx, ndx), take(nu, ndx), take(nu, nu)
        self.qx, self.qu, self.l = take(ndx), take(nu), take(1)
        self.c = take(nc)
        self.off_C = o
        self.Cx, self.Cu = take(nc, ndx), take(nc, nu)
        self.e = take(ne)
        self.off_E = o
        self.Ex, self.Eu = take(ne, ndx), take(ne, nu)
        t = self.term
        o = 0

        def take_t(rows, cols=None):
            nonlocal o
            n = rows * (cols or 1)
            v = t[o:o + n]
            o += n
            return v if cols is None else v.reshape(cols, rows).T
        self.PNmat, self.pN, self.lN = take_t(ndx, ndx), take_t(ndx), take_t(1)
        self.cN, self.CN = take_t(ncN), take_t(ncN, ndx)
        self.eN, self.EN = take_t(neN), take_t(neN, ndx)

    def __call__(self) -> None:
        self._eval()

    def cost(self) -> float:
        return float(self.l.sum() + self.lN[0])

    def gap_l1(self) -> float:
        return float(np.abs(self.f).sum())


@dataclass
class Duals:
    s: np.ndarray
    lam: np.ndarray
    sN: np.ndarray
    lamN: np.ndarray
    y: np.ndarray
    yN: np.ndarray

    def copy(self) -> "Duals":
        return Duals(*(a.copy() for a in (self.s, self.lam, self.sN, self.lamN, self.y,
                                           self.yN)))
