"""The public Python API: ``from qm_pin import ...`` and ``import ocp`` give the documented
entry points (``__all__``, and the public modules named in it), each with a docstring;
``ocp.solve(pb, "auto")`` is what ``qm-pin optimize`` solves, without writing a file.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import os
import subprocess
import sys
import types
from dataclasses import replace
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def public_surface() -> dict[str, object]:
    """{qualified name: object} of ``__all__`` of qm_pin and ocp, and of every module that an
    ``__all__`` names (recursively)."""
    out: dict[str, object] = {}
    todo = [importlib.import_module("qm_pin"), importlib.import_module("ocp")]
    seen = set()
    while todo:
        module = todo.pop()
        if module.__name__ in seen:
            continue
        seen.add(module.__name__)
        assert isinstance(getattr(module, "__all__", None), list), module.__name__
        assert len(set(module.__all__)) == len(module.__all__), module.__name__
        for name in module.__all__:
            obj = getattr(module, name)
            out[f"{module.__name__}.{name}"] = obj
            if isinstance(obj, types.ModuleType):
                todo.append(obj)
    return out


def _documented_data(module: types.ModuleType, name: str) -> bool:
    """A module-level constant is documented by a ``#:`` comment above its assignment or a
    string right after it, in the module that assigns it (or one it re-exports from)."""
    candidates = [module] + [sys.modules[m] for m in sorted(sys.modules)
                             if m.split(".")[0] == module.__name__.split(".")[0]
                             and sys.modules[m] is not None]
    for mod in candidates:
        try:
            source = inspect.getsource(mod)
        except (OSError, TypeError):
            continue
        lines = source.splitlines()
        body = ast.parse(source).body
        for i, node in enumerate(body):
            targets = node.targets if isinstance(node, ast.Assign) else \
                [node.target] if isinstance(node, ast.AnnAssign) else []
            if not any(isinstance(t, ast.Name) and t.id == name for t in targets):
                continue
            above = lines[node.lineno - 2].strip() if node.lineno >= 2 else ""
            after = body[i + 1] if i + 1 < len(body) else None
            if above.startswith("#:") or (isinstance(after, ast.Expr) and isinstance(
                    getattr(after, "value", None), ast.Constant)
                    and isinstance(after.value.value, str)):
                return True
    return False


def _undocumented(qualified: str, obj: object) -> bool:
    module = sys.modules[qualified.rpartition(".")[0]]
    name = qualified.rpartition(".")[2]
    if isinstance(obj, types.ModuleType):
        return not (obj.__doc__ or "").strip()
    if inspect.isclass(obj):
        doc = obj.__dict__.get("__doc__") or ""
        # a dataclass without a docstring gets its signature as one: not documentation
        return not doc.strip() or doc.startswith(f"{obj.__name__}(")
    if callable(obj):
        return not (inspect.getdoc(obj) or "").strip()
    return not _documented_data(module, name)


def test_the_public_surface_is_found():
    surface = public_surface()
    for name in ("qm_pin.Params", "qm_pin.TABLE_II", "qm_pin.generate_urdf",
                 "qm_pin.cross_validate", "qm_pin.simulate", "qm_pin.SimConfig",
                 "qm_pin.export_html", "qm_pin.QmPinError", "qm_pin.sim.simulate_batch",
                 "ocp.Problem", "ocp.canonical", "ocp.demining", "ocp.solve", "ocp.optimize",
                 "ocp.vehicle_named", "ocp.run_mpc", "ocp.mpc.MpcConfig",
                 "ocp.vehicles.from_files"):
        assert name in surface, name
    assert len(surface) > 80


def test_every_public_name_has_a_docstring():
    missing = sorted(q for q, obj in public_surface().items() if _undocumented(q, obj))
    assert missing == []


def test_the_docstring_check_can_fail(tmp_path, monkeypatch):
    """The check itself: a dataclass without a docstring and a bare constant are caught."""
    (tmp_path / "probe_mod.py").write_text(
        "from dataclasses import dataclass\n\n@dataclass\nclass Bare:\n    x: int = 0\n\n"
        "LIMIT = 3\n#: documented\nKNOWN = 4\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    probe = importlib.import_module("probe_mod")
    assert _undocumented("probe_mod.Bare", probe.Bare)
    assert _undocumented("probe_mod.LIMIT", probe.LIMIT)
    assert not _undocumented("probe_mod.KNOWN", probe.KNOWN)


def test_the_package_docstrings_say_what_is_internal():
    import ocp
    import qm_pin

    for pkg in (qm_pin, ocp):
        assert "__all__" in pkg.__doc__ and "internal" in pkg.__doc__
    assert "csolver" in ocp.__doc__ and "ocp.mpc" in ocp.__doc__


def test_import_qm_pin_is_light():
    """``import qm_pin`` loads neither CasADi nor Pinocchio: names are imported on first use."""
    code = ("import sys, qm_pin; heavy = [m for m in ('casadi', 'pinocchio', 'meshcat') "
            "if m in sys.modules]; qm_pin.Params; assert 'qm_pin.model.params' in sys.modules; "
            "print(heavy)")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, env=env, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "[]", res.stdout + res.stderr


def test_unknown_names_raise_attribute_error():
    import ocp
    import qm_pin

    for pkg in (qm_pin, ocp):
        with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
            pkg.nonsense  # noqa: B018
        assert set(pkg.__all__) <= set(dir(pkg))


def test_solve_auto_is_what_optimize_solves_and_writes_nothing(tmp_path, monkeypatch):
    """The canonical problem with a 1.7 N thrust bound: gn ends on the bound and hands over
    to csolver (measured: converged, thrust_max active), in ocp.solve and in ocp.optimize."""
    import numpy as np

    from ocp import canonical, optimize, solve

    pb = canonical()
    pb = pb.with_(bounds=replace(pb.bounds, thrust_max=1.7))
    monkeypatch.chdir(tmp_path)
    sol = solve(pb, "auto")
    assert list(tmp_path.iterdir()) == []
    assert sol.solver == "csolver" and sol.success and "thrust_max" in sol.summary()[
        "active_bounds"]
    assert sol.notes == ["gn ended on a control bound: solved again by csolver from its result"]
    outcome = optimize(pb, "auto", tmp_path / "o", html=False)
    assert outcome.solution.solver == "csolver" and sol.notes[0] in outcome.notes
    assert np.array_equal(outcome.solution.X, sol.X) and np.array_equal(outcome.solution.U,
                                                                        sol.U)
    assert (tmp_path / "o" / "summary.json").is_file()
    plain = solve(canonical())  # no bound active: gn alone, no note
    assert plain.solver == "gn" and plain.success and plain.notes == []


def test_solve_names_its_solvers_and_refuses_others():
    from ocp import SOLVERS, OcpError, canonical, choose_solver, solve

    assert "auto" not in SOLVERS and set(SOLVERS) == {"gn", "csolver", "ipopt", "fatrop"}
    for name in ("auto",) + SOLVERS:
        assert f"'{name}'" in solve.__doc__ or f'"{name}"' in solve.__doc__, name
    with pytest.raises(OcpError, match="choose auto, ipopt, fatrop, gn, csolver"):
        solve(canonical(knots=10), "newton")
    assert choose_solver(canonical(knots=10), "auto", hard_target=True) == "csolver"
    with pytest.raises(OcpError, match="hard target needs the csolver"):
        solve(canonical(knots=10), "gn", hard_target=True)
