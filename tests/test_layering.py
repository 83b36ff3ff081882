"""Layering: the packages form layers and every import goes down them (or stays inside its
layer); every module imports alone; no import cycle (not even one hidden in a function); no
import of another module's private names; code and docs cite the project's own pages
(docs/conventions.md), never a file outside the repository.

The import graph is read with :mod:`ast` from the sources of ``qm_pin`` and ``ocp``: an edge for
every ``import`` / ``from ... import`` of a project module, at module level, inside a function or
under ``if TYPE_CHECKING`` alike.
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("qm_pin", "ocp")

#: Known exceptions (none left): an entry must still occur, so the lists only shrink.
KNOWN_PRIVATE_IMPORTS: set[tuple[str, str]] = set()
KNOWN_OUTSIDE_REFERENCES: set[str] = set()


def project_modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = project_modules()


def _from_targets(module: str, path: Path, node: ast.ImportFrom) -> list[tuple[str, str | None]]:
    """(module, name) of each name of a ``from ... import``: (submodule, None) for a module."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    base = node.module or ""
    if node.level:
        anchor = package.split(".")
        anchor = anchor[:len(anchor) - (node.level - 1)]
        base = ".".join(anchor + ([node.module] if node.module else []))
    out: list[tuple[str, str | None]] = []
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        out.append((sub, None) if sub in MODULES else (base, alias.name))
    return out


def _imports(module: str, path: Path):
    """(target module, imported name or None, line) of every import in ``module``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, None, node.lineno
        elif isinstance(node, ast.ImportFrom):
            for target, name in _from_targets(module, path, node):
                yield target, name, node.lineno


def _owner(target: str) -> str | None:
    """The project module that ``target`` names (or a parent of it), or None."""
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


def module_edges(module: str, path: Path) -> dict[str, int]:
    """{project module imported by ``module``: first line}."""
    edges: dict[str, int] = {}
    for target, _, line in _imports(module, path):
        owner = _owner(target)
        if owner and owner != module:
            edges.setdefault(owner, line)
    return edges


def import_graph() -> dict[str, dict[str, int]]:
    return {module: module_edges(module, path) for module, path in MODULES.items()}


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_graph_reader_sees_imports_inside_functions(tmp_path):
    """The checker itself: a cycle through a function-level import is found."""
    graph = {"a": {"b": 3}, "b": {"a": 9}, "c": {"a": 1}}
    assert cycles(graph) == [["a", "b"]]
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from ..infra import atomic\n    import ocp.run\n")
    assert module_edges("qm_pin.sim.probe", probe) == {"qm_pin.infra.atomic": 2, "ocp.run": 3}


def test_no_import_cycles_between_project_modules():
    graph = import_graph()
    found = cycles(graph)
    detail = [" ; ".join(f"{a} -> {b} (line {graph[a][b]})" for a in comp for b in graph[a]
                         if b in comp) for comp in found]
    assert not found, detail


# --- layers ---------------------------------------------------------------------------------

#: The layers, lowest first: layer -> (rank, its packages).  A module may import its own layer
#: and any layer of a lower rank; layers of the same rank are independent of each other.
#: ``qm_pin`` itself (its ``__init__``, the facade) is only that one module.
LAYERS: dict[str, tuple[int, tuple[str, ...]]] = {
    "infrastructure": (0, ("qm_pin.infra",)),
    "model": (1, ("qm_pin.model",)),
    "viewer": (2, ("qm_pin.viewer",)),
    "simulation": (3, ("qm_pin.sim",)),
    "validation": (4, ("qm_pin.validation",)),
    "optimisation": (4, ("ocp",)),
    "application": (5, ("qm_pin", "qm_pin.cli", "qm_pin.commands", "qm_pin.studies")),
}


def layer_of(module: str) -> str | None:
    """The layer of ``module``: the one of the longest package of LAYERS that holds it."""
    best, length = None, -1
    for layer, (_, packages) in LAYERS.items():
        for pkg in packages:
            inside = module == pkg or (pkg != "qm_pin" and module.startswith(pkg + "."))
            if inside and len(pkg) > length:
                best, length = layer, len(pkg)
    return best


def back_edges(graph: dict[str, dict[str, int]]) -> list[str]:
    """Every import that does not go down the layers, as ``a (layer) -> b (layer), line n``."""
    out = []
    for a, targets in sorted(graph.items()):
        la = layer_of(a)
        for b, line in sorted(targets.items()):
            lb = layer_of(b)
            if la is None or lb is None or la == lb or LAYERS[la][0] > LAYERS[lb][0]:
                continue
            out.append(f"{a} ({la}, rank {LAYERS[la][0]}) imports {b} ({lb}, rank "
                       f"{LAYERS[lb][0]}) at line {line}")
    return out


def test_every_module_is_in_a_layer_and_every_package_of_the_table_exists():
    outside = sorted(m for m in MODULES if layer_of(m) is None)
    assert not outside, f"put these modules in a package of LAYERS: {outside}"
    for layer, (_, packages) in LAYERS.items():
        for pkg in packages:
            assert pkg in MODULES, f"{layer}: {pkg} is not a module of the project"


def test_imports_go_down_the_layers():
    found = back_edges(import_graph())
    assert not found, "\n".join(found)


def test_the_layer_check_catches_a_back_edge(tmp_path):
    """The checker itself, on a synthetic graph and on a module read from a file: an import
    upwards (module level, inside a function, under TYPE_CHECKING) and one between two layers
    of the same rank are caught and named; downward and same-layer imports are not."""
    graph = {"qm_pin.model.params": {"qm_pin.infra.errors": 3, "qm_pin.model.lie": 4,
                                     "qm_pin.sim.api": 5},
             "ocp.run": {"qm_pin.sim": 2, "qm_pin.validation.hand_model": 7},
             "qm_pin.cli": {"qm_pin.commands.options": 1, "ocp": 2, "qm_pin": 3}}
    assert back_edges(graph) == [
        "ocp.run (optimisation, rank 4) imports qm_pin.validation.hand_model (validation, "
        "rank 4) at line 7",
        "qm_pin.model.params (model, rank 1) imports qm_pin.sim.api (simulation, rank 3) at "
        "line 5"]
    probe = tmp_path / "probe.py"
    probe.write_text("from typing import TYPE_CHECKING\n"
                     "from ..infra import checks\n"
                     "from ..commands import options\n"
                     "if TYPE_CHECKING:\n"
                     "    from qm_pin.viewer import scene\n"
                     "def f():\n"
                     "    import ocp.run\n")
    found = back_edges({"qm_pin.model.probe": module_edges("qm_pin.model.probe", probe)})
    assert [f.split(" imports ")[1].split(" (")[0] for f in found] == [
        "ocp.run", "qm_pin.commands.options", "qm_pin.viewer.scene"]
    assert all(f.startswith("qm_pin.model.probe (model, rank 1)") for f in found)
    assert {f.rsplit(" ", 1)[1] for f in found} == {"3", "5", "7"}


def _package_path(pkg: str) -> str:
    """The file or folder of a package of LAYERS, as the README writes it."""
    path = MODULES[pkg].relative_to(REPO)
    return f"{path.parent}/" if path.name == "__init__.py" and pkg != "qm_pin" else str(path)


def _layout_rows(text: str) -> list[tuple[list[str], list[str]]]:
    """(layers, paths) of each row of the table under the README's "## Code layout"."""
    section = text.split("\n## Code layout\n", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and len(cells) >= 3 and cells[0] not in ("layer", "---"):
            rows.append(([n.strip() for n in cells[0].split(",")],
                         re.findall(r"`([^`]+)`", cells[1])))
    return rows


def test_the_readme_layout_is_the_layer_table():
    """The README's "Code layout" names every package of LAYERS, each in its own layer's row,
    and no path that does not exist."""
    rows = _layout_rows((REPO / "README.md").read_text(encoding="utf-8"))
    expected = {_package_path(pkg): layer for layer, (_, pkgs) in LAYERS.items() for pkg in pkgs}
    shown = {path: layers for layers, paths in rows for path in paths}
    assert set(shown) == set(expected), (sorted(set(shown) ^ set(expected)))
    wrong = {p: (shown[p], expected[p]) for p in shown if expected[p] not in shown[p]}
    assert not wrong, wrong
    # and the table of every module (docs/model.md) names only paths that exist
    model_page = (REPO / "docs" / "model.md").read_text(encoding="utf-8")
    for _, paths in _layout_rows(model_page):
        for path in paths:
            assert (REPO / path).exists(), f"docs/model.md names {path}"


def test_no_imports_of_another_modules_private_names():
    found = set()
    for module, path in MODULES.items():
        top = module.split(".")[0]
        for target, name, line in _imports(module, path):
            if not _owner(target):
                continue
            if name is not None and name.startswith("_") and not name.startswith("__"):
                found.add((module, f"{target}.{name}", line))
            parts = target.split(".")
            # a private module is private to its package: usable inside it, not from outside
            if any(p.startswith("_") and not p.startswith("__") for p in parts) \
                    and parts[0] != top:
                found.add((module, target, line))
        found |= _private_attributes(module, path)
    bad = {(m, t) for m, t, _ in found}
    assert bad - KNOWN_PRIVATE_IMPORTS == set(), sorted(found)
    assert KNOWN_PRIVATE_IMPORTS <= bad, "fixed: remove it from KNOWN_PRIVATE_IMPORTS"


def _private_attributes(module: str, path: Path) -> set[tuple[str, str, int]]:
    """``M._name`` where ``M`` is bound to another project module by an import."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    bound = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if _owner(alias.name):
                    bound[alias.asname or alias.name.split(".")[0]] = alias.name
        elif isinstance(node, ast.ImportFrom):
            for alias, (target, name) in zip(node.names, _from_targets(module, path, node)):
                if name is None:
                    bound[alias.asname or alias.name] = target
    out = set()
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in bound and node.attr.startswith("_")
                and not node.attr.startswith("__")):
            out.add((module, f"{bound[node.value.id]}.{node.attr}", node.lineno))
    return out


def test_the_private_name_reader_sees_attribute_access(tmp_path):
    path = tmp_path / "probe.py"
    path.write_text("from qm_pin.validation import hand_model as V\nfrom . import checks\n"
                    "x = V._sym(1)\ny = checks.compare\n")
    found = _private_attributes("qm_pin.probe", path)
    assert found == {("qm_pin.probe", "qm_pin.validation.hand_model._sym", 3)}


def test_benchmarks_use_public_names_only():
    for path in sorted((REPO / "benchmarks").glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and _owner(node.module or ""):
                private = [a.name for a in node.names if a.name.startswith("_")]
                assert not private, f"{path.name}:{node.lineno} imports {private}"


def test_references_point_inside_the_repository():
    needles = ("geometry" + ".md", "shared" + "/", "/" + "work/")
    files = [p for p in REPO.rglob("*") if p.is_file()
             and p.suffix in (".py", ".md", ".toml", ".urdf", ".cfg", ".txt", ".sh", ".c", ".cpp")
             and not any(part.startswith(".") for part in p.relative_to(REPO).parts)]
    hits = {}
    for path in files:
        text = path.read_text(encoding="utf-8", errors="replace")
        lines = [i + 1 for i, ln in enumerate(text.splitlines()) if any(n in ln for n in needles)]
        if lines:
            hits[str(path.relative_to(REPO))] = lines
    assert set(hits) - KNOWN_OUTSIDE_REFERENCES == set(), hits
    assert KNOWN_OUTSIDE_REFERENCES <= set(hits), "fixed: remove it from KNOWN_OUTSIDE_REFERENCES"
    assert (REPO / "docs" / "conventions.md").is_file()


_IMPORT_EACH_ALONE = textwrap.dedent("""
    import importlib, json, os, sys, traceback
    # Third-party libraries first (shared by every child, so each fork is fast); no project
    # module is loaded in this parent, so each child imports its module into a fresh project.
    for lib in ("numpy", "casadi", "pinocchio", "pinocchio.visualize", "scipy", "matplotlib",
                "matplotlib.pyplot",
                "meshcat", "tornado", "zmq"):
        try:
            importlib.import_module(lib)
        except ImportError:
            pass
    assert not [m for m in sys.modules if m.split(".")[0] in ("qm_pin", "ocp")]
    failures = {}
    for name in json.loads(sys.argv[1]):
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            try:
                importlib.import_module(name)
                msg = ""
            except BaseException:
                msg = traceback.format_exc(limit=-3)
            os.write(w, msg.encode())
            os._exit(0)
        os.close(w)
        with os.fdopen(r) as fh:
            msg = fh.read()
        _, status = os.waitpid(pid, 0)
        if msg or status:
            failures[name] = msg or f"exit status {status}"
    print(json.dumps(failures))
""")


def test_every_module_imports_alone_in_a_fresh_interpreter():
    names = sorted(MODULES)
    assert len(names) > 30 and {"qm_pin.infra.cache", "ocp.results", "ocp.vehicle",
                                "qm_pin.model.thrusters"} <= set(names)
    res = subprocess.run([sys.executable, "-c", _IMPORT_EACH_ALONE, json.dumps(names)],
                         capture_output=True, text=True, timeout=300, cwd=REPO,
                         env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
    assert res.returncode == 0, res.stderr[-2000:]
    failures = json.loads(res.stdout.strip().splitlines()[-1])
    assert failures == {}, failures
