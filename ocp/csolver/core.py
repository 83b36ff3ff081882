"""A stage-wise constrained OCP solver: primal-dual interior point on the Riccati recursion.

The problem (any vehicle: only CasADi Functions and dimensions come in, an
:class:`ocp.stage.StageModel`)

    min  sum_k ||r_k(x_k, u_k, p_k)||^2 + ||r_N(x_N, p_N)||^2
    s.t. x_{k+1} = F(x_k, u_k, p_k)     (on the state manifold: integrate / difference)
         c_k(x_k, u_k, p_k) <= 0,  c_N(x_N, p_N) <= 0     (box bounds on u included here)
         e_k(x_k, u_k, p_k)  = 0,  e_N(x_N, p_N)  = 0
         x_0 = x0

Unknowns: states X (multiple shooting), controls U, slacks s > 0 with c + s = 0, inequality
multipliers lam > 0, equality multipliers y.  Each iteration linearises in the tangent space
of every knot, with the gap f_k = F(x_k, u_k) (-) x_{k+1} (eq. S5: exactly linear in the
step of x_{k+1}), and takes the primal-dual Newton step of the barrier problem (barrier
parameter mu).  With Sigma = diag(lam / s), the slack and multiplier steps are eliminated
stage by stage (docs/solver.md, eqs. S1-S4):

    Hessian  += C' Sigma C + rho E' E                                            (S1)
    gradient += C' (Sigma (c + s) + mu / s) + E' (y + rho e)                      (S2)
    dlam = Sigma (C dz + c + s) + mu / s - lam,    ds = -(c + s) - C dz            (S3)
    y+   = y + rho (e + E dz)                                                       (S4)

so the condensed step is an unconstrained LQ problem of the same stage structure, solved by
the Riccati recursion of ``ocp/riccati.c`` (condensing and costate loops in csolver.c).
Equalities enter as a proximal (augmented Lagrangian) term with a large rho and a
multiplier update every iteration: the fixed point has e = 0 exactly.  Hessian:
Gauss-Newton far from a solution, then the Lagrangian one (exact cost Hessian, constraint
and dynamics curvature times their multipliers).  The forward pass is the closed-loop
nonlinear rollout of eq. S6 (as Crocoddyl's FDDP).  Fraction-to-the-boundary (tau = 0.995)
keeps s, lam > 0; a filter line search on (theta, phi) with

    theta = sum |f_k|_1 + |c + s|_1 + |e|_1,    phi = J - mu sum log s

globalises the step; mu follows IPOPT's monotone rule (decrease when the barrier problem is
solved to 10 mu).  The KKT certificate (:class:`ocp.certificate.Kkt`) is measured at the
returned point with the dynamics multipliers (costates) that zero the state rows of the
Lagrangian gradient.

The solver by job: the problem data and buffers (:mod:`ocp.csolver.data`), the compiled
trial and stage functions (:mod:`ocp.csolver.functions`, the LQ data of
:func:`ocp.stage.lq_function`), the filter line search (:mod:`ocp.csolver.search`), the
certificate (:mod:`ocp.csolver.kkt`) and here the Newton step and the solve loop.
"""

from __future__ import annotations

import time

import numpy as np

from ..certificate import Kkt
from ..riccati import RiccatiSolver
from ..stage import StageModel
from .data import CsolverError, CsolverResult, Data, Duals, matvec
from .functions import clib, gap_function, trial_function
from .kkt import Certificate
from .search import FilterSearch

_KAPPA_EPS = 10.0
HESSIANS = ("auto", "gauss_newton", "lagrangian")
ROLLOUTS = ("auto", "nonlinear", "linear")
#: Largest shooting gap of a guess that counts as a motion (rollout 'auto').
_FEASIBLE_GUESS = 1e-6
#: 'auto' switches from Gauss-Newton to the Lagrangian Hessian after a full step with
#: primal infeasibility below this.
_SWITCH_FEASIBILITY = 1e-4
#: ... and a relative cost change below this (Gauss-Newton has stalled: it is close).
_SWITCH_DECREASE = 0.1
_REG_MAX = 1e8           #: largest Levenberg-Marquardt weight on |du|^2
#: rollout 'auto' from a motion: the closed-loop pass gives way to plain multiple shooting
#: (from the current point) when, without a certificate, it has taken this many
#: Lagrangian-Hessian iterations, or this many in all, or needed a Levenberg-Marquardt
#: weight this large.  Measured with the closed-loop pass on 100 random demining targets
#: (bench_csolver.py --random 100 --seed 0): 5-17 Lagrangian iterations, 10-46 in all,
#: weights <= 1e-6, so none of them switches; on Borinot's canonical reach it crawls at
#: full steps (108 iterations, 72 with the switch, 21 with plain shooting); on the
#: generated tilted hexarotor of tests/generated_vehicle.py its weight reaches 1e-4 in 5
#: iterations and it does not converge in 300 (64 with the switch, Euler steps).
_NEWTON_PATIENCE, _ROLLOUT_PATIENCE, _ROLLOUT_REG = 25, 50, 1e-3




class Iterate(FilterSearch, Certificate):
    """The current primal-dual point, its data and the Newton direction."""

    def __init__(self, ocp: StageModel, N: int, P: np.ndarray, PN: np.ndarray, x0: np.ndarray,
                 compile_c: bool | str, rho: float, mu0: float, reg: float,
                 rollout: str = "nonlinear") -> None:
        self.ocp, self.N = ocp, N
        f = trial_function(ocp, N, P.shape[1], PN.size, compile_c)
        o = ocp.ndx * ocp.ndx + ocp.ndx * ocp.nu
        self.f_slice = slice(o, o + ocp.ndx)
        self.d = Data(f, ocp, N, P.shape[1], PN.size)
        self.d.P[:], self.d.PN[:] = P, PN
        self.x0 = np.asarray(x0, dtype=float)
        self.riccati = RiccatiSolver(N, ocp.ndx, ocp.nu)
        self.cond = np.zeros((N, self.d.L))
        self.term = np.zeros(ocp.ndx * ocp.ndx + ocp.ndx + 1)
        self.rho, self.mu, self.reg = rho, mu0, reg
        self.reg_ok = reg
        self.curvature = True
        self.costates = np.zeros((N, ocp.ndx))
        self.ru = np.zeros((N, ocp.nu))
        self.lib = clib()
        self.filter: list[tuple[float, float]] = []
        self.theta_max = np.inf
        self.X, self.U = np.zeros((N + 1, ocp.nx)), np.zeros((N, ocp.nu))
        self.snap: np.ndarray | None = None     # stage block at the current point
        self.tsnap: np.ndarray | None = None
        self.rollout = rollout

    # evaluation at X (+) alpha dX
    def evaluate(self, alpha: float) -> None:
        d = self.d
        d.X[:], d.U[:], d.alpha[0] = self.X, self.U, alpha
        d.dX[:], d.dU[:] = self.riccati.dX, self.riccati.dU
        D = getattr(self, "duals", None)
        if D is not None and self.curvature:
            d.LAM[:], d.Y[:], d.LAMN[:], d.YN[:] = D.lam, D.y, D.lamN, D.yN
            d.PI[:] = self.costates
            d.WC[0] = 1.0
        else:
            d.LAM[:] = d.Y[:] = d.PI[:] = d.LAMN[:] = d.YN[:] = d.WC[:] = 0.0
        N, m = self.N, self.ocp.nu * self.ocp.ndx
        d.K[:] = self.riccati.work[:N * m].reshape(N, m)     # feedback gains of riccati.c
        if self.snap is not None:
            d.FG[:] = self.snap[:, self.f_slice]
        d.RL[0] = 1.0 if self.rollout == "linear" else 0.0
        d()

    def start(self, X: np.ndarray, U: np.ndarray) -> None:
        """Evaluate the guess as given (its gaps too: the forward pass keeps them at 0)."""
        self.X[:], self.U[:] = X, U
        self.riccati.dX[:], self.riccati.dU[:] = 0.0, 0.0
        self.d.FG[:] = np.array(gap_function(self.ocp, self.N, self.d.P.shape[1])(
            X[:-1].T, U.T, X[1:].T, self.d.P.T)).T
        self.evaluate(0.0)
        d = self.d
        s = np.maximum(-d.c, 1e-2)
        sN = np.maximum(-d.cN, 1e-2)
        self.duals = Duals(s, self.mu / s, sN, self.mu / sN, np.zeros((self.N, d.ne)),
                            np.zeros(d.neN))
        self.keep()

    def keep(self) -> None:
        """Store the data of the current (accepted) point."""
        self.snap, self.tsnap = self.d.stage.copy(), self.d.term.copy()

    def direction(self) -> None:
        d, D, mu, rho = self.d, self.duals, self.mu, self.rho
        N, ndx, nu = self.N, self.ocp.ndx, self.ocp.nu
        cond = self.cond
        cond[:] = d.stage[:, :d.L]
        lib, Lt = self.lib, d.stage.shape[1]
        if d.nc:
            sig = D.lam / D.s
            w = sig * (d.c + D.s) + mu / D.s                         # eq. S2
            lib.cs_condense(N, ndx, nu, d.nc, d.stage, Lt, d.off_C, np.ascontiguousarray(sig),
                            np.ascontiguousarray(w), cond, d.L)
        if d.ne:
            lib.cs_condense(N, ndx, nu, d.ne, d.stage, Lt, d.off_E,
                            np.full((N, d.ne), rho), np.ascontiguousarray(D.y + rho * d.e),
                            cond, d.L)
        t = self.term
        t[:] = d.term[:t.size]                                       # P_N, p_N, l_N
        PN = t[:ndx * ndx].reshape(ndx, ndx)                         # symmetric
        pN = t[ndx * ndx:ndx * ndx + ndx]
        if d.ncN:
            sigN = D.lamN / D.sN
            PN += d.CN.T @ (sigN[:, None] * d.CN)
            pN += d.CN.T @ (sigN * (d.cN + D.sN) + mu / D.sN)
        if d.neN:
            PN += rho * d.EN.T @ d.EN
            pN += d.EN.T @ (D.yN + rho * d.eN)
        reg = max(self.reg, self.reg_ok / 10)    # start near the last value that worked
        while self.riccati.solve(cond, t, reg) != 0 or not np.all(np.isfinite(self.riccati.dU)):
            reg = max(10 * reg, 1e-8)
            if reg > _REG_MAX:
                raise CsolverError("the condensed Newton system stays indefinite (NaN data)")
        self.reg_ok = reg
        dX, dU = self.riccati.dX, self.riccati.dU
        # eliminated variables (eq. S3, S4)
        if d.nc:
            dc = matvec(d.Cx, dX[:N]) + matvec(d.Cu, dU)
            self.ds = -(d.c + D.s) - dc
            self.dlam = sig * (dc + d.c + D.s) + mu / D.s - D.lam
        else:
            self.ds = self.dlam = np.zeros((N, 0))
        if d.ncN:
            dcN = d.CN @ dX[N]
            self.dsN = -(d.cN + D.sN) - dcN
            self.dlamN = sigN * (dcN + d.cN + D.sN) + mu / D.sN - D.lamN
        else:
            self.dsN = self.dlamN = np.zeros(0)
        self.dy = (rho * (d.e + matvec(d.Ex, dX[:N]) + matvec(d.Eu, dU)) if d.ne
                   else np.zeros((N, 0)))
        self.dyN = rho * (d.eN + d.EN @ dX[N]) if d.neN else np.zeros(0)


def _check(ocp: StageModel, X: np.ndarray, U: np.ndarray, hessian: str, rollout: str) -> None:
    N = U.shape[0]
    if X.shape != (N + 1, ocp.nx) or U.shape != (N, ocp.nu):
        raise CsolverError(f"guess shapes X {X.shape}, U {U.shape} do not match N = {N}, "
                           f"nx = {ocp.nx}, nu = {ocp.nu}")
    if hessian not in HESSIANS:
        raise CsolverError(f"hessian must be one of {', '.join(HESSIANS)}, got {hessian!r}")
    if rollout not in ROLLOUTS:
        raise CsolverError(f"rollout must be one of {', '.join(ROLLOUTS)}, got {rollout!r}")


def _first_rollout(ocp: StageModel, X: np.ndarray, U: np.ndarray, P: np.ndarray,
                   rollout: str) -> str:
    """'auto': the closed-loop pass from a motion, plain shooting from a scattered guess."""
    if rollout != "auto":
        return rollout
    gaps = np.array(gap_function(ocp, U.shape[0], P.shape[1])(X[:-1].T, U.T, X[1:].T, P.T))
    return "nonlinear" if np.abs(gaps).max() <= _FEASIBLE_GUESS else "linear"


class _Loop:
    """The state of one solve between its named steps (:func:`solve`)."""

    def __init__(self, sv: Iterate, hessian: str, switch_rollout: bool, reg: float,
                 reg0: float) -> None:
        self.sv, self.hessian, self.switch_rollout = sv, hessian, switch_rollout
        self.reg, self.reg0 = reg, reg0
        sv.curvature = self.use_curvature = hessian == "lagrangian"
        self.status, self.it, self.history, self.newton_its = "max_iter", 0, [], 0

    def begin(self) -> None:
        sv = self.sv
        self.kkt, self.bar = sv.kkt()
        self.J_prev = sv.d.cost()
        self.best_feasibility, self.best = self.kkt.feasibility, _snapshot(sv, self.kkt)

    def update_barrier(self, kappa_eps: float, mu_min: float) -> None:
        """IPOPT's monotone rule: decrease mu while the barrier problem is solved to
        kappa_eps mu."""
        sv = self.sv
        while self.bar <= kappa_eps * sv.mu and sv.mu > mu_min:
            sv.mu = max(mu_min, min(0.2 * sv.mu, sv.mu ** 1.5))
            sv.filter.clear()
            self.kkt, self.bar = sv.kkt()

    def newton_direction(self) -> bool:
        """The Newton direction; an indefinite Lagrangian system falls back to one
        Gauss-Newton step.  False (status set) when no direction exists."""
        sv = self.sv
        try:
            sv.direction()
            return True
        except CsolverError:
            if not sv.curvature:
                self.status = "indefinite_newton_system"     # NaN data: keep the point
                return False
        sv.curvature = False
        sv.riccati.dX[:], sv.riccati.dU[:] = 0.0, 0.0
        sv.evaluate(0.0)
        sv.keep()
        try:
            sv.direction()
            return True
        except CsolverError:
            self.status = "indefinite_newton_system"
            return False
        finally:
            sv.curvature = self.use_curvature

    def search(self) -> float | None:
        """The line search; on failure a larger Levenberg-Marquardt weight (0.0: try again)
        or None (status set: stop)."""
        sv = self.sv
        alpha = sv.line_search()
        if alpha == 0.0:
            if sv.reg < _REG_MAX:           # Levenberg-Marquardt: shorter, safer step
                sv.reg = min(_REG_MAX, max(100 * sv.reg, 1e-6))
                return 0.0
            self.status = "line_search_failed"
            self.kkt, self.bar = sv.kkt()
            return None
        # a step cut by the line search (not by the fraction to the boundary, which only
        # says that a bound is near) makes the Levenberg-Marquardt weight grow
        sv.reg = max(self.reg, sv.reg / 10) if alpha == 1.0 else (
            min(_REG_MAX, 10 * sv.reg) if alpha < 0.25 * sv.last_a_p else sv.reg)
        return alpha

    def accepted(self, alpha: float) -> None:
        """After an accepted step: certificate, Hessian and forward-pass switches, history."""
        sv = self.sv
        self.it += 1
        self.kkt, self.bar = sv.kkt()
        J_new = sv.d.cost()
        if (self.hessian == "auto" and not self.use_curvature and alpha == 1.0
                and self.kkt.feasibility < _SWITCH_FEASIBILITY
                and abs(self.J_prev - J_new) < _SWITCH_DECREASE * abs(self.J_prev)):
            sv.curvature = self.use_curvature = True       # close: Newton on the Lagrangian
            sv.evaluate(0.0)
            sv.keep()
        self.J_prev = J_new
        self.newton_its += bool(sv.curvature)
        self._maybe_plain_shooting()
        kkt = self.kkt
        self.history.append((sv.d.cost(), kkt.stationarity, kkt.feasibility,
                             kkt.complementarity, sv.mu, alpha, sv.last_a_p, sv.reg,
                             float(sv.curvature)))
        if kkt.feasibility < self.best_feasibility:
            self.best_feasibility, self.best = kkt.feasibility, _snapshot(sv, kkt)

    def _maybe_plain_shooting(self) -> None:
        """The closed-loop pass crawls: plain shooting from here, as from a new start."""
        sv = self.sv
        if (self.switch_rollout and sv.rollout == "nonlinear" and not self.kkt.ok()
                and (self.newton_its >= _NEWTON_PATIENCE or self.it >= _ROLLOUT_PATIENCE
                     or sv.reg >= _ROLLOUT_REG)):
            sv.rollout, sv.reg, sv.reg_ok, sv.theta_max = "linear", self.reg0, self.reg0, np.inf
            sv.filter.clear()
            sv.curvature = self.use_curvature = self.hessian == "lagrangian"
            sv.evaluate(0.0)
            sv.keep()

    def result(self, elapsed: float) -> CsolverResult:
        """The last point, or without a certificate the least infeasible iterate."""
        res = _snapshot(self.sv, self.kkt)
        if not self.kkt.ok() and self.best is not None \
                and self.best_feasibility < self.kkt.feasibility:
            res = self.best
        return CsolverResult(**res, status=self.status, success=res["kkt"].ok(),
                             iterations=self.it, solve_time_s=elapsed, history=self.history)


def solve(ocp: StageModel, x0: np.ndarray, X: np.ndarray, U: np.ndarray, P: np.ndarray,
          PN: np.ndarray, max_iter: int = 200, compile_c: bool | str = True, rho: float = 1e6,
          mu0: float = 1e-6, mu_min: float = 1e-11, reg: float = 1e-9,
          reg0: float = 1e-9, hessian: str = "auto",
          rollout: str = "auto", kappa_eps: float = _KAPPA_EPS) -> CsolverResult:
    """Solve ``ocp`` from the guess (X, U) (X[0] must be x0).  See the module docstring.

    ``hessian``: 'gauss_newton' (2 J_r' J_r, PSD: from poor guesses), 'lagrangian' (exact
    cost Hessian plus the curvature of the constraints and of the dynamics times their
    multipliers: fast near a solution, may be indefinite far from it; an indefinite
    iteration falls back to Gauss-Newton) or 'auto' (Gauss-Newton until a full step leaves
    the primal infeasibility below 1e-4 and changes the cost by less than 10 %, then
    'lagrangian').  ``rollout``: 'nonlinear' (closed-loop forward pass, eq. S6), 'linear'
    (X (+) alpha dX, plain multiple shooting) or 'auto' (nonlinear when the guess is a
    motion, its gaps below 1e-6; linear from a guess with gaps: measured more robust from
    scattered guesses, 10 of 10 against 4 of 10, benchmarks/README.md; and linear from the
    current point when the closed-loop pass has no certificate after _NEWTON_PATIENCE
    Lagrangian-Hessian iterations or _ROLLOUT_PATIENCE in all, or its Levenberg-Marquardt
    weight reaches _ROLLOUT_REG).  ``rho``: proximal
    weight of the equalities; ``mu0``, ``mu_min``, ``kappa_eps``: barrier start, floor and
    the factor of IPOPT's update rule; ``reg0`` / ``reg``: first and smallest
    Levenberg-Marquardt weight on |du|^2.  Success means the certificate's three residuals
    are below the documented tolerances
    (TOL_*); the same rule for the API, the command line and the benchmarks.
    """
    _check(ocp, X, U, hessian, rollout)
    P = np.atleast_2d(np.asarray(P, dtype=float))
    N = U.shape[0]
    gap_function(ocp, N, P.shape[1])                       # built once per structure
    X = np.array(X, dtype=float)
    X[0] = x0
    trial_function(ocp, N, P.shape[1], np.size(PN), compile_c)   # build (and compile) once
    t0 = time.perf_counter()
    first = _first_rollout(ocp, X, U, P, rollout)
    sv = Iterate(ocp, N, P, np.asarray(PN, dtype=float).ravel(), x0, compile_c, rho, mu0,
                 reg0, first)
    loop = _Loop(sv, hessian, rollout == "auto", reg, reg0)
    sv.start(X, U)
    loop.begin()
    while True:
        if loop.kkt.ok():
            loop.status = "converged"
            break
        if loop.it >= max_iter:
            break
        loop.update_barrier(kappa_eps, mu_min)
        if not loop.newton_direction():
            break
        alpha = loop.search()
        if alpha is None:
            break
        if alpha == 0.0:
            continue
        loop.accepted(alpha)
    return loop.result(time.perf_counter() - t0)


def _snapshot(sv: Iterate, kkt: Kkt) -> dict:
    d, D = sv.d, sv.duals
    return dict(X=sv.X.copy(), U=sv.U.copy(), cost=d.cost(), kkt=kkt, lam=D.lam.copy(),
                lam_N=D.lamN.copy(), y=D.y.copy(), y_N=D.yN.copy(), c=d.c.copy(),
                c_N=d.cN.copy())
