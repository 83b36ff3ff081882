"""The lean receding-horizon solver: compiled once per structure, preallocated, warm-started.

Per control step (:meth:`RecedingHorizon.step`, docs/mpc.md):

1. shift the previous plan by the control period (interpolated between knots when the
   period is a fraction of the knot step), set x_0 to the measured state and the reference
   window r_0..r_N;
2. a fixed budget of Gauss-Newton iterations (real-time iteration: full steps, no line
   search): one call of the compiled LQ data (:func:`ocp.mpc.model.evaluate_function`), one
   Riccati solve of ``ocp/riccati.c`` (:class:`ocp.riccati.RiccatiSolver`), the update
   ``X (+) dX``, ``clip(U + dU)``;
3. return u_0.  A Riccati failure or a non-finite step keeps the previous plan (shifted)
   and reports ``ok = False``; the caller applies its first control.

The compiled functions are called through CasADi's ``Function.buffer`` on numpy arrays
(no conversion per call), as :mod:`ocp.gauss_newton` does.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from qm_pin.infra.compile import InPlaceCall, compiled

from ..memo import BoundedCache
from ..riccati import RiccatiSolver, stage_length
from . import model as Mo

#: Levenberg-Marquardt term on Q_uu of the Riccati pass (the barrier keeps Q_uu > 0 anyway).
_MU_REG = 1e-8
#: gcc flags of the generated LQ code (as the simulator's closed loop: -O3 -march=native).
_FLAGS = ("-O3", "-march=native")


@dataclass
class StepInfo:
    ok: bool
    iterations: int
    solve_time_s: float
    message: str = ""


_FUNCTIONS: BoundedCache[tuple[ca.Function, ca.Function]] = BoundedCache(16)


def functions(st: Mo.MpcStructure, compile_c: bool = True):
    """(evaluate, retract) Functions of a structure, compiled once (cached on disk)."""
    def build() -> tuple[ca.Function, ca.Function]:
        fs = [Mo.evaluate_function(st), Mo.retract_function(st)]
        if compile_c:
            fs = [compiled(f, st.key, _FLAGS, fallback=True) for f in fs]
        return tuple(fs)

    return _FUNCTIONS.get_or_build((st.key, compile_c), build)


class RecedingHorizon:
    """Preallocated buffers and compiled functions of one MPC structure."""

    def __init__(self, st: Mo.MpcStructure, G: np.ndarray, compile_c: bool = True) -> None:
        pb = st.problem
        veh, act = pb.vehicle, pb.actuation
        N, NX, NU, NDX = st.knots, veh.nx, act.nu, veh.ndx
        self.st, self.N = st, N
        self.nq = veh.nq
        self.RL = Mo.ref_layout(veh, act)
        self.GL = Mo.global_layout(veh, act, st.kinds)
        self.X, self.U = np.zeros((N + 1, NX)), np.zeros((N, NU))
        self.R = np.zeros((N + 1, self.RL.size))
        self.G = np.array(G, dtype=float)
        self.stage = np.zeros((N, stage_length(NDX, NU)))
        self.term = np.zeros(NDX * NDX + NDX + 1)
        self.Xn = np.zeros((N + 1, NX))
        self.riccati = RiccatiSolver(N, NDX, NU)
        ev, rt = functions(st, compile_c)
        self._eval = InPlaceCall(ev, [self.X, self.U, self.R, self.G], [self.stage, self.term])
        self._retract = InPlaceCall(rt, [self.X, self.riccati.dX], [self.Xn])
        self.lb = self.GL.part(self.G, "u_min").copy()
        self.ub = self.GL.part(self.G, "u_max").copy()
        self._d = self.GL.slices["d"]
        self.cost = float("nan")

    # ------------------------------------------------------------------ set-up
    def set_disturbance(self, d: np.ndarray) -> None:
        self.G[self._d] = d

    def initialise(self, X: np.ndarray, U: np.ndarray) -> None:
        self.X[:], self.U[:] = X, U

    def shift(self, fraction: float) -> None:
        """Move the plan ``fraction`` of a knot step forward in time (0 < fraction <= 1);
        the last knot holds its state and control."""
        X, U = self.X, self.U
        s = fraction
        if s >= 1.0 - 1e-12:
            X[:-1] = X[1:].copy()
            U[:-1] = U[1:].copy()
            return
        X[:-1] = (1 - s) * X[:-1] + s * X[1:]
        U[:-1] = (1 - s) * U[:-1] + s * U[1:]
        quat = X[:, 3:7]
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)

    # ------------------------------------------------------------------ one control step
    def iterate(self, x0: np.ndarray, iterations: int) -> StepInfo:
        """x_0 := x0, then ``iterations`` Gauss-Newton steps; the plan is in X, U."""
        t0 = time.perf_counter()
        self.X[0] = x0
        backup_X, backup_U = self.X.copy(), self.U.copy()
        rc = self.riccati
        for it in range(iterations):
            self._eval()
            status = rc.solve(self.stage, self.term, _MU_REG)
            if status != 0 or not np.all(np.isfinite(rc.dU)) or \
                    not np.all(np.isfinite(rc.dX)):
                self.X[:], self.U[:] = backup_X, backup_U
                why = (f"Riccati: Q_uu not positive definite at knot {status - 1}"
                       if status else "non-finite step")
                return StepInfo(False, it, time.perf_counter() - t0, why)
            self._retract()
            self.X[:] = self.Xn
            np.clip(self.U + rc.dU, self.lb, self.ub, out=self.U)
        self.cost = float(self.stage[:, -1].sum() + self.term[-1])
        return StepInfo(True, iterations, time.perf_counter() - t0)
