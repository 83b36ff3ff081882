"""One optimisation as the command line runs it: solve, check, save, report.

``optimize(problem, solver)`` solves, writes trajectory.npz / summary.json / the figure (and
the viewer's HTML when :mod:`qm_pin.viewer` is importable) as one set, and raises
:class:`OcpError` with the solver's status and the best-found end-effector error when the
target is not reached or a bound is violated -- after saving the best-found motion under
the partial names (``trajectory.partial.npz``, ``summary.partial.json`` with
``"status": "failed"``), so that a previous optimum in the same folder is kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from qm_pin.infra import checks as C
from qm_pin.infra.errors import InputError

from .problem import OcpError, Problem
from .results import Solution, save
from .solvers import AUTO, DEFAULT_MAX_ITER, SOLVERS, choose_solver, solve

#: End-effector error (m) above which a target counts as not reached.
EE_TOLERANCE = 1e-3
#: Constraint violation (dynamics defects and bounds, SI units) counted as feasible.
FEASIBILITY_TOLERANCE = 1e-6


@dataclass
class Outcome:
    """What :func:`optimize` returns: the solution, the files written, notes for the reader."""

    solution: Solution
    paths: dict[str, Path]
    notes: list[str]


def state_bounds_on(pb: Problem) -> list[str]:
    """The bounds of ``pb`` that gn cannot hold (state, path and end constraints)."""
    b = pb.bounds
    names = [f"{n}{_OPTION.get(n, '')}" for n in ("tilt_max", "body_floor", "ee_floor",
                                                   "joint_min", "joint_max")
             if getattr(b, n) is not None]
    return names + (["stationary_final (--stationary)"] if pb.stationary_final else [])


_OPTION = {"tilt_max": " (--tilt-max)", "body_floor": " (--floor)", "ee_floor": " (--ee-floor)"}


def _refuse_gn(pb: Problem) -> None:
    """One line naming the bounds that --solver gn cannot hold, and where to go."""
    on = state_bounds_on(pb)
    if pb.free_time:
        raise OcpError("the gn solver needs a fixed final time: use --solver ipopt for "
                       "--free-time")
    if on:
        raise OcpError(f"the gn solver holds control bounds only, and this problem has "
                       f"{', '.join(on)}: use --solver csolver or auto (the constrained "
                       f"Riccati solver; ipopt and fatrop take them too)")


#: The solvers that run compiled CasADi code (``compile_c``).
_COMPILED = ("gn", "csolver")
#: Ceiling of the iterations of one solve.
MAX_ITER = 100_000
METHODS = ("shooting", "collocation")


def check_request(pb, solver, out_dir, method, max_iter, html, ee_tolerance) -> None:
    """Types, ranges and conflicts of :func:`optimize`'s arguments, before any solve."""
    C.instance("pb", pb, Problem, "an ocp.Problem")
    C.choice("solver", solver, ("auto",) + tuple(SOLVERS))
    C.choice("method", method, METHODS)
    C.integer("max_iter", max_iter, 1, MAX_ITER)
    C.flag("html", html)
    C.number("ee_tolerance", ee_tolerance, 0.0, 1.0, lo_open=True, unit="m")
    C.output_dir("out_dir", out_dir)
    if solver == "gn" and method != "shooting":
        raise InputError("the gn solver is a shooting method: use --transcription shooting, "
                         "or --solver ipopt/fatrop for collocation")


def optimize(pb: Problem, solver: str = AUTO, out_dir: str | Path = "optimize_out",
             method: str = "shooting", max_iter: int = DEFAULT_MAX_ITER, html: bool = True,
             ee_tolerance: float = EE_TOLERANCE, hard_target: bool = False,
             compile_c: bool | str = "background") -> Outcome:
    """Solve ``pb`` (:func:`ocp.solvers.solve`), save the results in ``out_dir``; OcpError
    (after saving) on failure.

    ``hard_target``: the final end-effector target as an equality (csolver only).
    ``compile_c`` (gn and csolver): 'background' answers at once on a structure never solved
    before (CasADi's virtual machine while its compiled code builds in a detached process,
    for the next run; the same result), True waits for the compiled code, False never
    compiles.
    """
    check_request(pb, solver, out_dir, method, max_iter, html, ee_tolerance)
    C.flag("hard_target", hard_target)
    if not (isinstance(compile_c, bool) or compile_c == "background"):
        raise InputError(f"compile_c must be True, False or 'background'; got {compile_c!r}")
    name = choose_solver(pb, solver, method, hard_target)
    if hard_target and name != "csolver":
        raise OcpError(f"--hard-target needs --solver csolver (or auto), not {name}")
    if name == "gn":
        _refuse_gn(pb)
    kwargs: dict = {"max_iter": max_iter}
    if hard_target:
        kwargs["hard_target"] = True
    if solver == AUTO or name != "gn":
        kwargs["method"] = method
    if solver == AUTO or name in _COMPILED:
        kwargs["compile_c"] = compile_c
    sol = solve(pb, solver, **kwargs)
    name = sol.solver
    notes = list(sol.notes)
    summary = sol.summary()
    err, viol = summary["ee_final_error_m"], summary["max_constraint_violation"]
    worst = max(summary["ee_target_errors_m"])
    why = sol.extra.get("worst_violation")        # csolver: the most violated constraint
    failed = not sol.success or worst > ee_tolerance or viol > FEASIBILITY_TOLERANCE
    writer = None
    if not html:
        notes.append("viewer export skipped")
    elif failed:
        notes.append("no viewer page for a failed solve")
    else:
        writer = _viewer_writer(pb)
        if writer is None:
            notes.append("qm_pin.viewer not available: no HTML written")
    paths = save(sol, out_dir, failed=failed, html=writer, summary=summary)
    if "html" in paths:
        notes.append(f"wrote {paths.pop('html')}")
    if failed:
        raise OcpError(
            f"target not reached: solver {name} ended with status '{sol.status}' after "
            f"{sol.iterations} iterations; best end-effector error {worst:.4g} m "
            f"(final {err:.4g} m, tolerance {ee_tolerance:g} m), constraint violation "
            f"{viol:.2g}{'; ' + why if why else ''}; the target may lie outside the "
            f"workspace or the rotor limits (best-found motion in {paths['npz']}; earlier "
            "results kept)")
    return Outcome(sol, paths, notes)


def _viewer_writer(pb: Problem):
    """``write(arrays, path)`` of the viewer's standalone page, or None without a viewer."""
    try:
        from qm_pin.viewer import export_html
    except ImportError:
        return None

    def write(arrays: dict, path: Path) -> None:
        if pb.vehicle.params is None:   # the URDF and thrusters travel in the arrays
            export_html(arrays, path)
        else:
            export_html(arrays, path, params=pb.vehicle.params)

    return write
