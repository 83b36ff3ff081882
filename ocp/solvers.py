"""The solvers of :class:`ocp.problem.Problem` behind one entry, :func:`solve`: ``auto``
(:func:`choose_solver`), the Gauss-Newton Riccati solver of :mod:`ocp.gauss_newton` (``gn``),
the constrained Riccati interior point of :mod:`ocp.csolver` (``csolver``), and IPOPT and
fatrop (CasADi plugins).  :func:`solve` returns the :class:`ocp.results.Solution` and writes
no file (:func:`ocp.run.optimize` solves with it, then checks and saves).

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

#: The solvers by name.
SOLVERS = ("ipopt", "fatrop", "gn", "csolver")
#: The name that lets :func:`choose_solver` pick one of :data:`SOLVERS` for the problem.
AUTO = "auto"
#: Iterations of one solve by ``auto`` (and by ``qm-pin optimize``).
DEFAULT_MAX_ITER = 300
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


def choose_solver(pb: Problem, solver: str = AUTO, method: str = "shooting",
                  hard_target: bool = False) -> str:
    """The solver that ``solver`` names; for ``"auto"``: csolver for a ``hard_target``, IPOPT
    for collocation, else gn when it supports ``pb`` (fixed time, no state or path bound, no
    stationary end; :func:`solve` hands over to csolver when gn ends on a control bound),
    else csolver (every fixed-time shooting problem of any vehicle), else IPOPT (free final
    time)."""
    if solver != AUTO:
        return solver
    if hard_target:
        return "csolver"
    if method != "shooting":
        return "ipopt"
    from .csolver.adapter import supports as csolver_supports
    from .gauss_newton import supports as gn_supports

    if gn_supports(pb):
        return "gn"
    return "csolver" if csolver_supports(pb) else "ipopt"


def solve(pb: Problem, solver: str = AUTO, **kwargs) -> Solution:
    """Solve ``pb`` and return the :class:`~ocp.results.Solution`; no file is written.

    ``solver``: ``"auto"`` (:func:`choose_solver`, as ``qm-pin optimize``), ``"gn"``,
    ``"csolver"``, ``"ipopt"`` or ``"fatrop"``.  ``kwargs`` go to that solver
    (:func:`ocp.gauss_newton.solve_gn`, :func:`ocp.csolver.solve_csolver`, :func:`solve_nlp`:
    ``max_iter``, ``warm``, ``method``, ``hard_target``, ...).  ``"auto"`` takes ``method``
    ('shooting' or 'collocation'), ``max_iter`` (default :data:`DEFAULT_MAX_ITER`), ``warm``,
    ``hard_target`` and ``compile_c``; when gn ends without its certificate (e.g. on a thrust
    bound) it solves again with csolver (IPOPT for a free final time) from gn's result, and
    says so in ``Solution.notes``.  The figures of the Solution are recomputed from its X, U.
    """
    if solver == AUTO:
        return _solve_auto(pb, **kwargs)
    if solver not in SOLVERS:
        raise OcpError(f"unknown solver '{solver}' (choose {AUTO}, {', '.join(SOLVERS)})")
    if kwargs.get("hard_target") and solver != "csolver":
        raise OcpError(f"a hard target needs the csolver solver (or auto), not {solver}")
    if solver == "gn":
        from .gauss_newton import solve_gn

        return solve_gn(pb, **kwargs)
    if solver == "csolver":        # the constrained Riccati interior point
        from .csolver import solve_csolver

        return solve_csolver(pb, **kwargs)
    return solve_nlp(pb, solver, **kwargs)


def _solve_auto(pb: Problem, method: str = "shooting", max_iter: int = DEFAULT_MAX_ITER,
                warm: Solution | None = None, hard_target: bool = False,
                compile_c: bool = True) -> Solution:
    name = choose_solver(pb, AUTO, method, hard_target)
    opts: dict = {"max_iter": max_iter, "warm": warm}
    if name in ("gn", "csolver"):
        opts["compile_c"] = compile_c
    if name != "gn":
        opts["method"] = method
    if hard_target:
        opts["hard_target"] = True
    sol = solve(pb, name, **opts)
    if name != "gn" or sol.success:
        return sol
    from .csolver.adapter import supports as csolver_supports

    again = "csolver" if csolver_supports(pb) else "ipopt"
    why = ("on a control bound" if sol.status == "control_bound_active"
           else f"with status '{sol.status}'")
    retry: dict = {"max_iter": max_iter, "warm": sol, "method": method}
    if again == "csolver":
        retry["compile_c"] = compile_c
    out = solve(pb, again, **retry)
    out.notes.append(f"gn ended {why}: solved again by {again} from its result")
    return out
