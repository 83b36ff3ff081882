"""NLP solvers for :class:`ocp.problem.Problem`: IPOPT and fatrop (CasADi plugins), and the
Gauss-Newton Riccati solver of :mod:`ocp.gauss_newton`.

IPOPT and fatrop get exact first and second derivatives from CasADi.  fatrop runs with
``structure_detection='auto'``: it finds the stage structure (x_k, u_k, gap constraints)
from the stage-ordered decision vector of :mod:`ocp.transcription` and solves its Newton
systems by a Riccati recursion.  Both report their own status word; the figures of the
returned :class:`ocp.results.Solution` are recomputed from its X, U.
"""

from __future__ import annotations

import time
import casadi as ca
import numpy as np

from .problem import OcpError, Problem
from .results import Solution
from .transcription import Nlp, initial_guess, transcribe

SOLVERS = ("ipopt", "fatrop", "gn", "csolver")
#: IPOPT return statuses that count as success.
_SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level", "success", "Converged"}


def _options(name: str, nlp: Nlp, tol: float, max_iter: int, verbose: bool,
             jit: bool) -> dict:
    opts: dict = {"print_time": False}
    if jit:
        opts.update(jit=True, compiler="shell",
                    jit_options={"compiler": "gcc", "flags": ["-O1"], "verbose": False})
    if name == "ipopt":
        opts["ipopt"] = {"tol": tol, "max_iter": max_iter, "print_level": 5 if verbose else 0,
                         "sb": "yes", "mu_strategy": "adaptive", "linear_solver": "mumps"}
    else:
        opts.update(structure_detection="auto", equality=nlp.equality, debug=False)
        opts["fatrop"] = {"tol": tol, "max_iter": max_iter,
                          "print_level": 5 if verbose else 0}
    return opts


def build_nlp_solver(pb: Problem, solver: str = "ipopt", method: str = "shooting",
                     tol: float = 1e-8, max_iter: int = 500, verbose: bool = False,
                     jit: bool = False) -> tuple[ca.Function, Nlp]:
    """(nlpsol Function, Nlp) for ``pb``: build once, call many times (warm starts)."""
    if solver not in ("ipopt", "fatrop"):
        raise OcpError(f"unknown NLP solver '{solver}' (choose ipopt or fatrop)")
    if solver == "fatrop" and (pb.free_time or method != "shooting"):
        raise OcpError("fatrop here needs multiple shooting and a fixed final time "
                       "(use --solver ipopt for collocation or a free final time)")
    nlp = transcribe(pb, method)
    opts = _options(solver, nlp, tol, max_iter, verbose, jit)
    try:
        return ca.nlpsol(f"ocp_{solver}", solver, nlp.nlp, opts), nlp
    except RuntimeError as exc:
        last = str(exc).strip().splitlines()[-1][:160]
        raise OcpError(f"{solver} could not be set up for this problem: {last}") from None


def solve_nlp(pb: Problem, solver: str = "ipopt", method: str = "shooting",
              warm: Solution | None = None, tol: float = 1e-8, max_iter: int = 500,
              verbose: bool = False, jit: bool = False,
              built: tuple[ca.Function, Nlp] | None = None) -> Solution:
    """Solve ``pb`` with IPOPT or fatrop, from hover or from a previous solution."""
    S, nlp = built or build_nlp_solver(pb, solver, method, tol, max_iter, verbose, jit)
    if warm is not None and warm.problem.knots == pb.knots:
        w0 = initial_guess(pb, nlp, warm.X, warm.U)
    else:
        w0 = initial_guess(pb, nlp)
    t0 = time.perf_counter()
    res = S(x0=w0, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    elapsed = time.perf_counter() - t0
    st = S.stats()
    X, U, T = nlp.unpack(np.array(res["x"]))
    status = str(st.get("return_status", "unknown"))
    success = bool(st.get("success", False)) or status in _SUCCESS
    if solver == "fatrop":
        status = "Solve_Succeeded" if success else f"fatrop return code {status}"
    iters = int(st.get("iter_count", st.get("iterations", {}).get("iter", [-1])[-1]
                       if isinstance(st.get("iterations"), dict) else -1))
    return Solution(problem=pb, X=X, U=U, horizon=T if T is not None else pb.horizon,
                    solver=solver, status=status, success=success, iterations=iters,
                    solve_time_s=elapsed, extra={"transcription": method})


def solve(pb: Problem, solver: str = "ipopt", **kwargs) -> Solution:
    """Solve ``pb`` with ``solver`` in ('ipopt', 'fatrop', 'gn')."""
    if solver not in SOLVERS:
        raise OcpError(f"unknown solver '{solver}' (choose {', '.join(SOLVERS)})")
    if solver == "gn":
        from .gauss_newton import solve_gn

        return solve_gn(pb, **kwargs)
    if solver == "csolver":        # the constrained Riccati interior point (issue 11)
        from .csolver import solve_csolver

        return solve_csolver(pb, **kwargs)
    return solve_nlp(pb, solver, **kwargs)

