"""The compiled functions of the constrained solver: the trial point of a step (closed-loop
or plain multiple-shooting forward pass, eq. S6) with the LQ data of every stage there
(:func:`ocp.stage.lq_function`, Lagrangian Hessian with weight wc), the shooting gaps of a
guess, and the condensing / costate loops of csolver.c.  Each is built once per structure
and cached in memory (:class:`ocp.memo.BoundedCache`) and on disk (:mod:`qm_pin.infra.compile`).
"""

from __future__ import annotations

import ctypes
import hashlib
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from qm_pin.infra.compile import (EXACT_FLAGS, Background, code_stamp, compiled, compiled_c_library,
                                  compiler, indexed, note_no_compiler, record_index)

from ..memo import CODE_DIRS, BoundedCache
from ..stage import StageModel, lq_function, terminal_lq_function
from . import kernels_numpy
from .data import CsolverError


def _closed_loop_step(ocp: StageModel, n_p: int) -> ca.Function:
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


def _rollout_function(ocp: StageModel, N: int, n_p: int) -> ca.Function:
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


def _trial_function(ocp: StageModel, N: int, n_p: int, n_pN: int) -> ca.Function:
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
    stage = lq_function(ocp, n_p, "lagrangian").map(N)(Xn[:, :N], Un, Xn[:, 1:], P, LAM, Y,
                                                         PI, WC)
    term = terminal_lq_function(ocp, n_pN, "lagrangian")(Xn[:, N], PN, LAMN, YN, WC)
    outs = [ca.densify(o) for o in (Xn, Un, stage, term)]
    return ca.Function("cs_trial", [X, U, dX, dU, alpha, P, PN, LAM, Y, LAMN, YN, PI, WC,
                                    Kg, FG, RL], outs)


@lru_cache(maxsize=16)
def gap_function(ocp: StageModel, N: int, n_p: int) -> ca.Function:
    """(X_k, U_k, X_k+1, P) -> gaps F(x_k, u_k) (-) x_{k+1} of all stages (CasADi VM)."""
    x, u, xn, p = (ca.SX.sym("x", ocp.nx), ca.SX.sym("u", ocp.nu), ca.SX.sym("xn", ocp.nx),
                   ca.SX.sym("p", n_p))
    g = ca.Function("cs_gap", [x, u, xn, p], [ocp.difference(xn, ocp.dynamics(x, u, p))])
    return g.map(N)


def _structure_key(ocp: StageModel, N: int, n_p: int, n_pN: int, rollout: str) -> str:
    h = hashlib.sha256()
    for f in (ocp.dynamics, ocp.integrate, ocp.difference, ocp.running, ocp.terminal,
              ocp.path_ineq, ocp.terminal_ineq, ocp.path_eq, ocp.terminal_eq):
        h.update(b"-" if f is None else f.serialize().encode())
    h.update(f"{N}|{n_p}|{n_pN}|{rollout}".encode())
    return h.hexdigest()


_CACHE: BoundedCache[ca.Function] = BoundedCache(16)
#: Background builds of trial Functions served on the virtual machine meanwhile.
_PENDING: dict[str, Background] = {}
#: The virtual machine's results bit for bit (qm_pin.infra.compile.EXACT_FLAGS; against the former
#: -O3 -march=native: benchmarks/README.md, "Cold start").
_CASADI_FLAGS = EXACT_FLAGS
_KEYS: BoundedCache[tuple[StageModel, str]] = BoundedCache(64)
_SOURCE = Path(__file__).with_name("csolver.c")
#: As ocp/riccati.c: reassociation for vectorised dot products, never -ffast-math.
_C_FLAGS = ("-O3", "-march=native", "-fassociative-math", "-fno-signed-zeros",
            "-fno-trapping-math", "-fno-math-errno")
_DOUBLE_P = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")


@lru_cache(maxsize=1)
def clib():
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


def trial_function(ocp: StageModel, N: int, n_p: int, n_pN: int,
                   compile_c: bool | str = True) -> ca.Function:
    """The compiled (cached on disk and in memory) trial-point Function of a structure.

    ``compile_c``: True (compiled, built now if needed), False (CasADi's virtual machine)
    or 'background' (compiled if the library is there, else the virtual machine while a
    detached process builds it: :class:`qm_pin.infra.compile.Background`; the same results).
    """
    if compile_c not in (True, False, "background"):
        raise CsolverError(f"compile_c must be True, False or 'background', not {compile_c!r}")
    memo = _KEYS.get(id(ocp))
    if memo is None or memo[0] is not ocp:
        memo = _KEYS.put(id(ocp), (ocp, _structure_key(ocp, 0, 0, 0, "")))
    base = memo[1] + f"|{N}|{n_p}|{n_pN}|switch|"
    index = f"cs|{base}|{code_stamp(*CODE_DIRS)}"
    if compile_c:
        if base + "c" not in _CACHE:
            found = indexed(index, _CASADI_FLAGS)
            if found is not None:
                _CACHE.put(base + "c", found)
        if base + "c" in _CACHE:
            return _CACHE.get(base + "c")
    if compile_c == "background":
        vm = trial_function(ocp, N, n_p, n_pN, False)
        pending = _PENDING.get(base)
        if pending is None or pending.vm is not vm:
            pending = _PENDING[base] = Background(vm, base + "c", _CASADI_FLAGS)
            record_index(index, vm, base + "c", _CASADI_FLAGS)
        if not pending.poll():
            return vm
        del _PENDING[base]
        return _CACHE.put(base + "c", pending.function)
    key = base + ("c" if compile_c else "v")
    if key not in _CACHE:
        f = _trial_function(ocp, N, n_p, n_pN)
        if compile_c:
            record_index(index, f, key, _CASADI_FLAGS)
        _CACHE.put(key, compiled(f, key, _CASADI_FLAGS) if compile_c else f)
    return _CACHE.get(key)
