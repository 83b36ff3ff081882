"""A stage-wise constrained OCP solver: primal-dual interior point on the Riccati recursion.

The problem (any vehicle: only CasADi Functions and dimensions come in, see :class:`StageOcp`)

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
solved to 10 mu).  The KKT certificate (:class:`Kkt`) is measured at the returned point with
the dynamics multipliers (costates) that zero the state rows of the Lagrangian gradient.
"""

from __future__ import annotations

import ctypes
import hashlib
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from qm_pin.compile import (EXACT_FLAGS, PACKAGE_DIR, Background, code_stamp, compiled,
                            compiled_c_library, compiler, indexed, note_no_compiler,
                            record_index)
from qm_pin.errors import QmPinError

from ..riccati import RiccatiSolver, stage_length
from . import kernels_numpy

#: Documented tolerances of the certificate (docs/solver.md, "Stopping rule").
TOL_STATIONARITY = 1e-6   #: max |grad_u L| (cost units per control unit)
TOL_FEASIBILITY = 1e-8    #: max of gaps (tangent units), c_+ and |e| (SI units)
TOL_COMPLEMENTARITY = 1e-8  #: max |lam_i c_i|
_TAU = 0.995
_KAPPA_EPS = 10.0
_MIN_ALPHA = 1e-6
_GAMMA = 1e-5            #: filter margin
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


class CsolverError(QmPinError):
    """The constrained solver cannot be set up for a problem (bad dimensions or Functions)."""


@dataclass(frozen=True)
class StageOcp:
    """A multiple-shooting OCP given by CasADi Functions (see the module docstring).

    Stage Functions take (x, u, p) and terminal ones (x, p_N); ``p`` holds stage
    parameters (time step, targets, ...) that change without recompiling.  Missing
    constraint Functions mean no constraint of that kind.  Row names label the constraint
    rows in reports (e.g. 'thrust_max[2]').
    """

    nx: int
    ndx: int
    nu: int
    dynamics: ca.Function            #: F(x, u, p) -> x_next
    integrate: ca.Function           #: (x, dx) -> x (+) dx
    difference: ca.Function          #: (x, y) -> y (-) x, the inverse of integrate
    running: ca.Function             #: (x, u, p) -> r
    terminal: ca.Function            #: (x, pN) -> r
    path_ineq: ca.Function | None = None      #: (x, u, p) -> c <= 0
    terminal_ineq: ca.Function | None = None  #: (x, pN) -> c <= 0
    path_eq: ca.Function | None = None        #: (x, u, p) -> e = 0
    terminal_eq: ca.Function | None = None    #: (x, pN) -> e = 0
    path_ineq_names: tuple[str, ...] = ()
    terminal_ineq_names: tuple[str, ...] = ()
    path_eq_names: tuple[str, ...] = ()
    terminal_eq_names: tuple[str, ...] = ()

    def size_out(self, name: str) -> int:
        f = getattr(self, name)
        return 0 if f is None else int(f.size1_out(0))


@dataclass
class Kkt:
    """First-order optimality residuals at a point (docs/solver.md, "Certificate")."""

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

    def active_multipliers(self, ocp: StageOcp, tol: float = 1e-6) -> dict[str, dict]:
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


# --------------------------------------------------------------------------- compiled step

def _jac_at_zero(expr, d, z):
    return ca.substitute(ca.jacobian(expr, d), z, ca.DM.zeros(z.shape))


def _curvature(fn, args, lam, z, n1):
    """Blocks (xx, ux, uu) of the Hessian of lam' g at z = 0 (constraint curvature)."""
    if fn is None:
        return 0, 0, 0
    H = ca.substitute(ca.hessian(ca.dot(lam, fn(*args)), z)[0], z, ca.DM.zeros(z.shape))
    return H[:n1, :n1], H[n1:, :n1], H[n1:, n1:]


def _stage_function(ocp: StageOcp, n_p: int) -> ca.Function:
    """(x, u, xn, p, lam, y) -> [Riccati stage block ; constraint block] of one stage."""
    nx, ndx, nu = ocp.nx, ocp.ndx, ocp.nu
    x, u, xn, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("xn", nx), ca.SX.sym("p", n_p)
    lam = ca.SX.sym("lam", ocp.size_out("path_ineq"))
    y = ca.SX.sym("y", ocp.size_out("path_eq"))
    pi, wc = ca.SX.sym("pi", ndx), ca.SX.sym("wc")
    dx, du = ca.SX.sym("dx", ndx), ca.SX.sym("du", nu)
    z = ca.vertcat(dx, du)
    xp, up = ocp.integrate(x, dx), u + du
    gp = ocp.difference(xn, ocp.dynamics(xp, up, p))     # gap x_{k+1} (-) F, eq. S5
    A, B = _jac_at_zero(gp, dx, z), _jac_at_zero(gp, du, z)
    f = ca.substitute(gp, z, ca.DM.zeros(z.shape))
    rp = ocp.running(xp, up, p)
    r = ca.substitute(rp, z, ca.DM.zeros(z.shape))
    Jx, Ju = _jac_at_zero(rp, dx, z), _jac_at_zero(rp, du, z)
    Hxx, Hux, Huu = 2 * ca.mtimes(Jx.T, Jx), 2 * ca.mtimes(Ju.T, Jx), 2 * ca.mtimes(Ju.T, Ju)
    # wc = 1: exact Hessian of the cost (adds r' d2r), wc = 0: Gauss-Newton
    Hr = ca.substitute(ca.hessian(ca.sumsqr(rp), z)[0], z, ca.DM.zeros(z.shape))
    Hxx = Hxx + wc * (Hr[:ndx, :ndx] - Hxx)
    Hux = Hux + wc * (Hr[ndx:, :ndx] - Hux)
    Huu = Huu + wc * (Hr[ndx:, ndx:] - Huu)
    for fn, mult in ((ocp.path_ineq, lam), (ocp.path_eq, y)):
        cxx, cux, cuu = _curvature(fn, (xp, up, p), mult, z, ndx)
        Hxx, Hux, Huu = Hxx + cxx, Hux + cux, Huu + cuu
    Hd = ca.substitute(ca.hessian(ca.dot(pi, gp), z)[0], z, ca.DM.zeros(z.shape))
    Hxx, Hux, Huu = Hxx + Hd[:ndx, :ndx], Hux + Hd[ndx:, :ndx], Huu + Hd[ndx:, ndx:]
    blk = [A, B, f, Hxx, Hux, Huu, 2 * ca.mtimes(Jx.T, r), 2 * ca.mtimes(Ju.T, r), ca.sumsqr(r)]
    cons = []
    for fn in (ocp.path_ineq, ocp.path_eq):
        if fn is None:
            continue
        gp = fn(xp, up, p)
        cons += [ca.substitute(gp, z, ca.DM.zeros(z.shape)), _jac_at_zero(gp, dx, z),
                 _jac_at_zero(gp, du, z)]
    out = ca.vertcat(*[ca.vec(o) for o in blk + cons])
    return ca.Function("cs_stage", [x, u, xn, p, lam, y, pi, wc], [ca.densify(ca.cse(out))])


def _terminal_function(ocp: StageOcp, n_pN: int) -> ca.Function:
    nx, ndx = ocp.nx, ocp.ndx
    x, p, dx = ca.SX.sym("x", nx), ca.SX.sym("p", n_pN), ca.SX.sym("dx", ndx)
    lam, wc = ca.SX.sym("lam", ocp.size_out("terminal_ineq")), ca.SX.sym("wc")
    y = ca.SX.sym("y", ocp.size_out("terminal_eq"))
    xp = ocp.integrate(x, dx)
    rp = ocp.terminal(xp, p)
    r = ca.substitute(rp, dx, ca.DM.zeros(ndx))
    J = _jac_at_zero(rp, dx, dx)
    H = 2 * ca.mtimes(J.T, J)
    H = H + wc * (ca.substitute(ca.hessian(ca.sumsqr(rp), dx)[0], dx, ca.DM.zeros(ndx)) - H)
    for fn, mult in ((ocp.terminal_ineq, lam), (ocp.terminal_eq, y)):
        H = H + _curvature(fn, (xp, p), mult, dx, ndx)[0]
    parts = [H, 2 * ca.mtimes(J.T, r), ca.sumsqr(r)]
    for fn in (ocp.terminal_ineq, ocp.terminal_eq):
        if fn is None:
            continue
        gp = fn(xp, p)
        parts += [ca.substitute(gp, dx, ca.DM.zeros(ndx)), _jac_at_zero(gp, dx, dx)]
    out = ca.vertcat(*[ca.vec(o) for o in parts])
    return ca.Function("cs_term", [x, p, lam, y, wc], [ca.densify(ca.cse(out))])


def _closed_loop_step(ocp: StageOcp, n_p: int) -> ca.Function:
    """One stage of the nonlinear forward pass (eq. S6):

    u+ = u + alpha du + K (x+ (-) x - alpha dx),   x+_{k+1} = F(x+, u+) (+) (-(1 - alpha) f)

    (the gap f of the current point shrinks by (1 - alpha), as in Crocoddyl's FDDP).
    """
    nx, ndx, nu = ocp.nx, ocp.ndx, ocp.nu
    xp, xb, ub = ca.SX.sym("xp", nx), ca.SX.sym("xb", nx), ca.SX.sym("ub", nu)
    dx, du, K = ca.SX.sym("dx", ndx), ca.SX.sym("du", nu), ca.SX.sym("K", nu * ndx)
    f, a, p = ca.SX.sym("f", ndx), ca.SX.sym("a"), ca.SX.sym("p", n_p)
    u_new = ub + a * du + ca.mtimes(ca.reshape(K, nu, ndx), ocp.difference(xb, xp) - a * dx)
    x_next = ocp.integrate(ocp.dynamics(xp, u_new, p), -(1 - a) * f)
    return ca.Function("cs_closed_loop", [xp, xb, ub, dx, du, K, f, a, p], [x_next, u_new])


def _rollout_function(ocp: StageOcp, N: int, n_p: int) -> ca.Function:
    """(RL, X, U, dX, dU, alpha, P, K, FG) -> X+, U+: the trial point of a step.

    RL = 1: X+ = X (+) alpha dX, U+ = U + alpha dU (plain multiple shooting, 'linear');
    RL = 0: the closed-loop forward pass of :func:`_closed_loop_step` ('nonlinear').  One
    compiled Function serves both (a CasADi switch evaluates only the chosen branch), so
    the solver can change its forward pass without compiling again.
    """
    nx, ndx, nu = ocp.nx, ocp.ndx, ocp.nu
    X, U = ca.MX.sym("X", nx, N + 1), ca.MX.sym("U", nu, N)
    dX, dU = ca.MX.sym("dX", ndx, N + 1), ca.MX.sym("dU", nu, N)
    alpha, P = ca.MX.sym("alpha"), ca.MX.sym("P", n_p, N)
    Kg, FG = ca.MX.sym("K", nu * ndx, N), ca.MX.sym("FG", ndx, N)
    args = [X, U, dX, dU, alpha, P, Kg, FG]
    xs, dxs = ca.SX.sym("x", nx), ca.SX.sym("dx", ndx)
    retract = ca.Function("cs_retract", [xs, dxs], [ocp.integrate(xs, dxs)]).map(N + 1)
    linear = ca.Function("cs_linear", args, [retract(X, alpha * dX), U + alpha * dU])
    acc = _closed_loop_step(ocp, n_p).mapaccum("cs_forward", N)
    Xr, Un = acc(X[:, 0], X[:, :N], U, dX[:, :N], dU, Kg, FG, ca.repmat(alpha, 1, N), P)
    nonlinear = ca.Function("cs_nonlinear", args, [ca.horzcat(X[:, 0], Xr), Un])
    return ca.Function.conditional("cs_rollout", [nonlinear], linear)


def _trial_function(ocp: StageOcp, N: int, n_p: int, n_pN: int) -> ca.Function:
    """(X, U, dX, dU, alpha, ..., RL) -> trial X+, U+, stage data, terminal data.

    The trial point of :func:`_rollout_function` (RL = 1: linear, 0: closed loop).
    """
    nx, ndx, nu = ocp.nx, ocp.ndx, ocp.nu
    X, U = ca.MX.sym("X", nx, N + 1), ca.MX.sym("U", nu, N)
    dX, dU = ca.MX.sym("dX", ndx, N + 1), ca.MX.sym("dU", nu, N)
    alpha, P, PN = ca.MX.sym("alpha"), ca.MX.sym("P", n_p, N), ca.MX.sym("PN", n_pN)
    LAM = ca.MX.sym("LAM", ocp.size_out("path_ineq"), N)
    Y = ca.MX.sym("Y", ocp.size_out("path_eq"), N)
    LAMN = ca.MX.sym("LAMN", ocp.size_out("terminal_ineq"))
    YN = ca.MX.sym("YN", ocp.size_out("terminal_eq"))
    PI, WC = ca.MX.sym("PI", ndx, N), ca.MX.sym("WC")
    Kg, FG = ca.MX.sym("K", nu * ndx, N), ca.MX.sym("FG", ndx, N)
    RL = ca.MX.sym("RL")
    Xn, Un = _rollout_function(ocp, N, n_p)(RL, X, U, dX, dU, alpha, P, Kg, FG)
    stage = _stage_function(ocp, n_p).map(N)(Xn[:, :N], Un, Xn[:, 1:], P, LAM, Y, PI, WC)
    term = _terminal_function(ocp, n_pN)(Xn[:, N], PN, LAMN, YN, WC)
    outs = [ca.densify(o) for o in (Xn, Un, stage, term)]
    return ca.Function("cs_trial", [X, U, dX, dU, alpha, P, PN, LAM, Y, LAMN, YN, PI, WC,
                                    Kg, FG, RL], outs)


@lru_cache(maxsize=16)
def _gap_function(ocp: StageOcp, N: int, n_p: int) -> ca.Function:
    """(X_k, U_k, X_k+1, P) -> gaps F(x_k, u_k) (-) x_{k+1} of all stages (CasADi VM)."""
    x, u, xn, p = (ca.SX.sym("x", ocp.nx), ca.SX.sym("u", ocp.nu), ca.SX.sym("xn", ocp.nx),
                   ca.SX.sym("p", n_p))
    g = ca.Function("cs_gap", [x, u, xn, p], [ocp.difference(xn, ocp.dynamics(x, u, p))])
    return g.map(N)


def _structure_key(ocp: StageOcp, N: int, n_p: int, n_pN: int, rollout: str) -> str:
    h = hashlib.sha256()
    for f in (ocp.dynamics, ocp.integrate, ocp.difference, ocp.running, ocp.terminal,
              ocp.path_ineq, ocp.terminal_ineq, ocp.path_eq, ocp.terminal_eq):
        h.update(b"-" if f is None else f.serialize().encode())
    h.update(f"{N}|{n_p}|{n_pN}|{rollout}".encode())
    return h.hexdigest()


_CACHE: dict[str, ca.Function] = {}
#: The packages whose code builds the optimisers' graphs (their source is part of the index
#: keys of :func:`qm_pin.compile.indexed`).
CODE_DIRS = (str(Path(__file__).resolve().parents[1]), PACKAGE_DIR)
#: Background builds of trial Functions served on the virtual machine meanwhile.
_PENDING: dict[str, Background] = {}
#: The virtual machine's results bit for bit (qm_pin.compile.EXACT_FLAGS; against the former
#: -O3 -march=native: benchmarks/README.md, "Cold start").
_CASADI_FLAGS = EXACT_FLAGS
_KEYS: dict[int, tuple[StageOcp, str]] = {}
_SOURCE = Path(__file__).with_name("csolver.c")
#: As ocp/riccati.c: reassociation for vectorised dot products, never -ffast-math.
_C_FLAGS = ("-O3", "-march=native", "-fassociative-math", "-fno-signed-zeros",
            "-fno-trapping-math", "-fno-math-errno")
_DOUBLE_P = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")


@lru_cache(maxsize=1)
def _clib():
    """csolver.c, built once (same flags as ocp/riccati.c, no -ffast-math); without a C
    compiler its numpy counterpart (:mod:`ocp.csolver.kernels_numpy`)."""
    if compiler() is None:
        note_no_compiler()
        return kernels_numpy
    lib = compiled_c_library(_SOURCE, _C_FLAGS)
    I, P = ctypes.c_int, _DOUBLE_P
    lib.cs_condense.restype = None
    lib.cs_condense.argtypes = [I, I, I, I, P, I, I, P, P, P, I]
    lib.cs_costates.restype = None
    lib.cs_costates.argtypes = [I, I, I, P, I, P, P, P, P, P]
    return lib


def trial_function(ocp: StageOcp, N: int, n_p: int, n_pN: int,
                   compile_c: bool | str = True) -> ca.Function:
    """The compiled (cached on disk and in memory) trial-point Function of a structure.

    ``compile_c``: True (compiled, built now if needed), False (CasADi's virtual machine)
    or 'background' (compiled if the library is there, else the virtual machine while a
    detached process builds it: :class:`qm_pin.compile.Background`; the same results).
    """
    if compile_c not in (True, False, "background"):
        raise CsolverError(f"compile_c must be True, False or 'background', not {compile_c!r}")
    memo = _KEYS.get(id(ocp))
    if memo is None or memo[0] is not ocp:
        memo = _KEYS[id(ocp)] = (ocp, _structure_key(ocp, 0, 0, 0, ""))
    base = memo[1] + f"|{N}|{n_p}|{n_pN}|switch|"
    index = f"cs|{base}|{code_stamp(*CODE_DIRS)}"
    if compile_c:
        if base + "c" not in _CACHE:
            found = indexed(index, _CASADI_FLAGS)
            if found is not None:
                _remember(base + "c", found)
        if base + "c" in _CACHE:
            return _CACHE[base + "c"]
    if compile_c == "background":
        vm = trial_function(ocp, N, n_p, n_pN, False)
        pending = _PENDING.get(base)
        if pending is None or pending.vm is not vm:
            pending = _PENDING[base] = Background(vm, base + "c", _CASADI_FLAGS)
            record_index(index, vm, base + "c", _CASADI_FLAGS)
        if not pending.poll():
            return vm
        del _PENDING[base]
        _remember(base + "c", pending.function)
        return pending.function
    key = base + ("c" if compile_c else "v")
    if key not in _CACHE:
        f = _trial_function(ocp, N, n_p, n_pN)
        if compile_c:
            record_index(index, f, key, _CASADI_FLAGS)
        _remember(key, compiled(f, key, _CASADI_FLAGS) if compile_c else f)
    return _CACHE[key]


def _remember(key: str, f: ca.Function) -> None:
    _CACHE[key] = f
    if len(_CACHE) > 16:
        _CACHE.pop(next(iter(_CACHE)))


# --------------------------------------------------------------------------- the iterate

def _matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, m, n) @ (N, n) -> (N, m), stage by stage."""
    return np.matmul(M, v[:, :, None])[:, :, 0]


def _tmatvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, m, n)' @ (N, m) -> (N, n), stage by stage."""
    return np.matmul(v[:, None, :], M)[:, 0, :]


class _Data:
    """Zero-copy buffers of the compiled trial Function and views of its blocks."""

    def __init__(self, f: ca.Function, ocp: StageOcp, N: int, n_p: int, n_pN: int) -> None:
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
class _Duals:
    s: np.ndarray
    lam: np.ndarray
    sN: np.ndarray
    lamN: np.ndarray
    y: np.ndarray
    yN: np.ndarray

    def copy(self) -> "_Duals":
        return _Duals(*(a.copy() for a in (self.s, self.lam, self.sN, self.lamN, self.y,
                                           self.yN)))


class _Solver:
    def __init__(self, ocp: StageOcp, N: int, P: np.ndarray, PN: np.ndarray, x0: np.ndarray,
                 compile_c: bool | str, rho: float, mu0: float, reg: float,
                 rollout: str = "nonlinear") -> None:
        self.ocp, self.N = ocp, N
        f = trial_function(ocp, N, P.shape[1], PN.size, compile_c)
        o = ocp.ndx * ocp.ndx + ocp.ndx * ocp.nu
        self.f_slice = slice(o, o + ocp.ndx)
        self.d = _Data(f, ocp, N, P.shape[1], PN.size)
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
        self.lib = _clib()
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
        self.d.FG[:] = np.array(_gap_function(self.ocp, self.N, self.d.P.shape[1])(
            X[:-1].T, U.T, X[1:].T, self.d.P.T)).T
        self.evaluate(0.0)
        d = self.d
        s = np.maximum(-d.c, 1e-2)
        sN = np.maximum(-d.cN, 1e-2)
        self.duals = _Duals(s, self.mu / s, sN, self.mu / sN, np.zeros((self.N, d.ne)),
                            np.zeros(d.neN))
        self.keep()

    def keep(self) -> None:
        """Store the data of the current (accepted) point."""
        self.snap, self.tsnap = self.d.stage.copy(), self.d.term.copy()

    # ------------------------------------------------------------------ the Newton step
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
            dc = _matvec(d.Cx, dX[:N]) + _matvec(d.Cu, dU)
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
        self.dy = (rho * (d.e + _matvec(d.Ex, dX[:N]) + _matvec(d.Eu, dU)) if d.ne
                   else np.zeros((N, 0)))
        self.dyN = rho * (d.eN + d.EN @ dX[N]) if d.neN else np.zeros(0)

    # ------------------------------------------------------------------ merit and search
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

    # ------------------------------------------------------------------ certificate
    def kkt(self, barrier: bool = False) -> tuple[Kkt, float]:
        """(certificate at the current point, barrier-problem error for the mu update)."""
        d, D, N = self.d, self.duals, self.N
        lam, lamN = D.lam, D.lamN
        gx = d.qx + _tmatvec(d.Cx, lam) + _tmatvec(d.Ex, D.y)
        gu = d.qu + _tmatvec(d.Cu, lam) + _tmatvec(d.Eu, D.y)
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


def solve(ocp: StageOcp, x0: np.ndarray, X: np.ndarray, U: np.ndarray, P: np.ndarray,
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
    N = U.shape[0]
    if X.shape != (N + 1, ocp.nx) or U.shape != (N, ocp.nu):
        raise CsolverError(f"guess shapes X {X.shape}, U {U.shape} do not match N = {N}, "
                           f"nx = {ocp.nx}, nu = {ocp.nu}")
    P = np.atleast_2d(np.asarray(P, dtype=float))
    if hessian not in HESSIANS:
        raise CsolverError(f"hessian must be one of {', '.join(HESSIANS)}, got {hessian!r}")
    if rollout not in ROLLOUTS:
        raise CsolverError(f"rollout must be one of {', '.join(ROLLOUTS)}, got {rollout!r}")
    gap_function = _gap_function(ocp, N, P.shape[1])      # built once per structure
    X = np.array(X, dtype=float)
    X[0] = x0
    trial_function(ocp, N, P.shape[1], np.size(PN), compile_c)   # build (and compile) once
    t0 = time.perf_counter()
    switch_rollout = rollout == "auto"
    if rollout == "auto":      # closed-loop pass from a motion, shooting from a scattered guess
        gaps = np.array(gap_function(X[:-1].T, U.T, X[1:].T, P.T))
        rollout = "nonlinear" if np.abs(gaps).max() <= _FEASIBLE_GUESS else "linear"
    sv = _Solver(ocp, N, P, np.asarray(PN, dtype=float).ravel(), x0, compile_c, rho, mu0,
                 reg0, rollout)
    sv.curvature = use_curvature = hessian == "lagrangian"
    sv.start(X, U)
    status, it, history, newton_its = "max_iter", 0, [], 0
    kkt, bar = sv.kkt()
    J_prev = sv.d.cost()
    best_feasibility, best = kkt.feasibility, _snapshot(sv, kkt)
    while True:
        if kkt.ok():
            status = "converged"
            break
        if it >= max_iter:
            break
        while bar <= kappa_eps * sv.mu and sv.mu > mu_min:
            sv.mu = max(mu_min, min(0.2 * sv.mu, sv.mu ** 1.5))
            sv.filter.clear()
            kkt, bar = sv.kkt()
        try:
            sv.direction()
        except CsolverError:
            if not sv.curvature:
                status = "indefinite_newton_system"     # NaN data: keep the current point
                break
            # the Lagrangian Hessian is indefinite here: one step without the multiplier
            # curvature (Gauss-Newton)
            sv.curvature = False
            sv.riccati.dX[:], sv.riccati.dU[:] = 0.0, 0.0
            sv.evaluate(0.0)
            sv.keep()
            try:
                sv.direction()
            except CsolverError:
                status = "indefinite_newton_system"
                break
            finally:
                sv.curvature = use_curvature
        alpha = sv.line_search()
        if alpha == 0.0:
            if sv.reg < _REG_MAX:           # Levenberg-Marquardt: shorter, safer step
                sv.reg = min(_REG_MAX, max(100 * sv.reg, 1e-6))
                continue
            status = "line_search_failed"
            kkt, bar = sv.kkt()
            break
        # a step cut by the line search (not by the fraction to the boundary, which only
        # says that a bound is near) makes the Levenberg-Marquardt weight grow
        sv.reg = max(reg, sv.reg / 10) if alpha == 1.0 else (
            min(_REG_MAX, 10 * sv.reg) if alpha < 0.25 * sv.last_a_p else sv.reg)
        it += 1
        kkt, bar = sv.kkt()
        J_new = sv.d.cost()
        if (hessian == "auto" and not use_curvature and alpha == 1.0
                and kkt.feasibility < _SWITCH_FEASIBILITY
                and abs(J_prev - J_new) < _SWITCH_DECREASE * abs(J_prev)):
            sv.curvature = use_curvature = True       # close: Newton on the Lagrangian
            sv.evaluate(0.0)
            sv.keep()
        J_prev = J_new
        newton_its += bool(sv.curvature)
        if (switch_rollout and sv.rollout == "nonlinear" and not kkt.ok()
                and (newton_its >= _NEWTON_PATIENCE or it >= _ROLLOUT_PATIENCE
                     or sv.reg >= _ROLLOUT_REG)):
            # the closed-loop pass crawls: plain shooting from here, as from a new start
            sv.rollout, sv.reg, sv.reg_ok, sv.theta_max = "linear", reg0, reg0, np.inf
            sv.filter.clear()
            sv.curvature = use_curvature = hessian == "lagrangian"
            sv.evaluate(0.0)
            sv.keep()
        history.append((sv.d.cost(), kkt.stationarity, kkt.feasibility, kkt.complementarity,
                        sv.mu, alpha, sv.last_a_p, sv.reg, float(sv.curvature)))
        if kkt.feasibility < best_feasibility:
            best_feasibility, best = kkt.feasibility, _snapshot(sv, kkt)
    elapsed = time.perf_counter() - t0
    result = _snapshot(sv, kkt)
    if not kkt.ok() and best is not None and best_feasibility < kkt.feasibility:
        result = best           # no certificate: return the least infeasible iterate
    return CsolverResult(**result, status=status, success=result["kkt"].ok(), iterations=it,
                         solve_time_s=elapsed, history=history)


def _snapshot(sv: _Solver, kkt: Kkt) -> dict:
    d, D = sv.d, sv.duals
    return dict(X=sv.X.copy(), U=sv.U.copy(), cost=d.cost(), kkt=kkt, lam=D.lam.copy(),
                lam_N=D.lamN.copy(), y=D.y.copy(), y_N=D.yN.copy(), c=d.c.copy(),
                c_N=d.cN.copy())
