"""One optimisation as the command line runs it: solve, check, save, report.

``optimize(problem, solver)`` solves, writes trajectory.npz / summary.json / the figure (and
the viewer's HTML when :mod:`qm_pin.viewer` is importable), and raises :class:`OcpError`
with the solver's status and the best-found end-effector error, after saving, when the
target is not reached or a bound is violated.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .csolver.adapter import supports as csolver_supports
from .gauss_newton import supports
from .problem import OcpError, Problem
from .results import Solution, save
from .solvers import solve

#: End-effector error (m) above which a target counts as not reached.
EE_TOLERANCE = 1e-3
#: Constraint violation (dynamics defects and bounds, SI units) counted as feasible.
FEASIBILITY_TOLERANCE = 1e-6


@dataclass
class Outcome:
    solution: Solution
    paths: dict[str, Path]
    notes: list[str]


def choose_solver(pb: Problem, solver: str, method: str = "shooting") -> str:
    """'auto': gn when it supports the problem, else csolver (shooting, fixed time), else IPOPT."""
    if solver != "auto":
        return solver
    if supports(pb):
        return "gn"
    return "csolver" if method == "shooting" and csolver_supports(pb) else "ipopt"


def optimize(pb: Problem, solver: str = "auto", out_dir: str | Path = "optimize_out",
             method: str = "shooting", max_iter: int = 300, html: bool = True,
             ee_tolerance: float = EE_TOLERANCE, hard_target: bool = False) -> Outcome:
    """Solve ``pb``, save the results in ``out_dir``; OcpError (after saving) on failure.

    ``hard_target``: the final end-effector target as an equality (csolver only).
    """
    name = "csolver" if hard_target and solver == "auto" else choose_solver(pb, solver, method)
    kwargs = {"max_iter": max_iter}
    if hard_target:
        if name != "csolver":
            raise OcpError(f"--hard-target needs --solver csolver (or auto), not {name}")
        kwargs["hard_target"] = True
    if name != "gn":
        kwargs["method"] = method
    sol = solve(pb, name, **kwargs)
    notes = []
    if solver == "auto" and name == "gn" and sol.status == "control_bound_active":
        again = "csolver" if method == "shooting" and csolver_supports(pb) else "ipopt"
        notes.append(f"gn ended on a control bound: solved again by {again} from its result")
        sol = solve(pb, again, warm=sol, max_iter=max_iter, method=method)
        name = again
    paths = save(sol, out_dir)
    notes.append(_export_viewer(paths["npz"], pb) if html else "viewer export skipped")
    summary = sol.summary()
    err, viol = summary["ee_final_error_m"], summary["max_constraint_violation"]
    worst = max(summary["ee_target_errors_m"])
    why = sol.extra.get("worst_violation")        # csolver: the most violated constraint
    if not sol.success or worst > ee_tolerance or viol > FEASIBILITY_TOLERANCE:
        raise OcpError(
            f"target not reached: solver {name} ended with status '{sol.status}' after "
            f"{sol.iterations} iterations; best end-effector error {worst:.4g} m "
            f"(final {err:.4g} m, tolerance {ee_tolerance:g} m), constraint violation "
            f"{viol:.2g}{'; ' + why if why else ''}; the target may lie outside the "
            f"workspace or the rotor limits "
            f"(partial results in {Path(out_dir)})")
    return Outcome(sol, paths, notes)


def _export_viewer(npz: Path, pb: Problem) -> str:
    try:
        from qm_pin.viewer import export_html
    except ImportError:
        return "qm_pin.viewer not available: no HTML written"
    html = npz.with_name("trajectory.html")
    export_html(npz, html, params=pb.params)
    return f"wrote {html}"
