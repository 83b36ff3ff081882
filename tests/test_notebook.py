"""The tutorial notebook: committed without outputs, runs top to bottom, shows the viewer
inline, and prints the documentation's figures (docs/simulation.md, docs/optimisation.md)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK = ROOT / "examples" / "tutorial.ipynb"
CHANNELS = ("x", "y", "z", "psi", "th1", "th2")


def test_committed_notebook_has_no_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code
    for cell in code:
        assert cell.outputs == [] and cell.execution_count is None, cell.source[:60]


def _documented_exact_row() -> dict[str, str]:
    """The tracking table of docs/simulation.md, row `exact`: max |error| per channel."""
    for line in (ROOT / "docs" / "simulation.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] == "exact" and len(cells) == 7:
            return dict(zip(CHANNELS, cells[1:]))
    raise AssertionError("docs/simulation.md lost its tracking table")


def _text(cell) -> str:
    out = []
    for o in cell.get("outputs", []):
        out.append(o.get("text", ""))
        out.append(o.get("data", {}).get("text/plain", ""))
    return "".join(out)


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """The notebook run once (about 30 s, most of it building the compiled closed loop and
    running the paper's full 7 s scenario, so that its figures are the documentation's)."""
    work = tmp_path_factory.mktemp("tutorial")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    saved = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), saved) if p)
    try:  # the kernel imports this checkout's qm_pin; files go to a temporary folder
        nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                resources={"metadata": {"path": str(work)}}).execute()
    finally:
        if saved is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = saved
    nbformat.write(nb, work / "executed.ipynb")  # for a look when a test fails
    return nb, work


def test_notebook_runs_and_prints_the_documented_figures(executed):
    nb, work = executed
    text = "\n".join(_text(c) for c in nb.cells if c.cell_type == "code")
    assert "Traceback" not in text
    m = re.search(r"max \|error\| for t >= 0.1 s \(m or rad\): (.*)", text)
    assert m, "the simulation cell printed no tracking errors"
    got = dict(zip(m.group(1).split()[::2], map(float, m.group(1).split()[1::2])))
    # the notebook's Fig. 7 run is the documented one (both printed to 3 digits)
    assert got == {c: float(v) for c, v in _documented_exact_row().items()}
    # the canonical optimum's end-effector error, as docs/optimisation.md gives it
    page = " ".join((ROOT / "docs" / "optimisation.md").read_text(encoding="utf-8").split())
    documented = re.search(r"\*\*end-effector error ([0-9.e+-]+) m\*\*", page)
    printed = {float(v) for v in re.findall(r"end-effector error ([0-9.e+-]+) m", text)}
    assert documented and float(documented[1]) in printed, (documented, printed)
    assert "rnea: inverse dynamics" in text and "mj_inverse: inverse dynamics" in text
    for name in ("paper/fig7.png", "paper/results.html", "reach/trajectory.png",
                 "reach/trajectory.html"):
        assert (work / "tutorial_out" / name).stat().st_size > 1000, name


def test_notebook_shows_the_viewer_inline(executed):
    nb, _ = executed
    html = [o["data"]["text/html"] for c in nb.cells if c.cell_type == "code"
            for o in c.get("outputs", []) if "text/html" in o.get("data", {})]
    recorded = [h for h in html if "<iframe srcdoc=" in h]
    assert len(recorded) == 3  # the configuration, the paper run, the reach
    for h in recorded:  # the scene's objects are in the page, not fetched from a server
        assert "MeshCat" in h and "data:application/octet-binary;base64," in h
    live = [h for h in html if re.search(r'<iframe src="http://127\.0\.0\.1:\d+/static/', h)]
    assert len(live) == 1
    errata = [h for c in nb.cells for o in c.get("outputs", [])
              for h in [o.get("data", {}).get("text/markdown", "")] if "| eq. 38 |" in h]
    assert errata, "the errata table is missing"
