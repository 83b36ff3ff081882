"""`python -m build` makes a wheel and an sdist that carry every file the package reads, and
the wheel works installed on its own, from another folder.

Offline and fast: the build runs without isolation (`--no-isolation`, with this
environment's setuptools and `build`, both in the `test` extra), from a copy of the source
tree (so no build/ or egg-info lands in the repository).  The wheel is installed with
`--no-deps` into a new venv; that venv gets the dependencies (pin, casadi, numpy, ...) through
a .pth file naming this environment's site-packages and repeating its .pth hooks (pin's
cmeel.pth), except this environment's editable install of qm-pin.  Those folders come after
the new venv's own site-packages, so `import qm_pin` there is the installed wheel, which the
test checks.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest

from qm_pin.model.urdf import generate_urdf

ROOT = Path(__file__).resolve().parent.parent


def _project_version() -> str:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]

#: Files the package reads at run time, and where they must be in the wheel.
WHEEL_FILES = ("ocp/riccati.c", "ocp/csolver/csolver.c", "qm_pin/model/pincasadi/generator.cpp",
               "qm_pin-0.1.0.data/data/share/qm-pin/urdf/qm_pin.urdf")
SDIST_FILES = ("urdf/qm_pin.urdf", "ocp/riccati.c", "ocp/csolver/csolver.c",
               "qm_pin/model/pincasadi/generator.cpp",
               "docs/conventions.md", "tests/test_packaging.py", "MANIFEST.in",
               "LICENSE", "CITATION.cff", "CHANGELOG.md", "mkdocs.yml", "docs/index.md",
               "examples/README.md")


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=240, **kw)
    assert res.returncode == 0, f"{cmd}\n{res.stdout[-2000:]}\n{res.stderr[-2000:]}"
    return res


def _clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PIP_NO_INDEX"] = "1"  # offline: nothing may come from an index
    return env


@pytest.fixture(scope="module")
def dists(tmp_path_factory):
    pytest.importorskip("build")
    src = tmp_path_factory.mktemp("src")
    ignore = shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.egg-info", "build",
                                    "dist", "out", ".pytest_cache", ".hypothesis", "*.so",
                                    "*_out")
    for name in ("pyproject.toml", "MANIFEST.in", "README.md", "LICENSE", "CITATION.cff",
                 "CHANGELOG.md", "mkdocs.yml"):
        shutil.copy2(ROOT / name, src / name)
    for name in ("qm_pin", "ocp", "urdf", "tests", "docs", "examples", "benchmarks"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    out = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(out), str(src)],
         env=_clean_env())
    wheel, = out.glob("qm_pin-*.whl")
    sdist, = out.glob("qm_pin-*.tar.gz")
    return wheel, sdist


def test_wheel_and_sdist_carry_the_data(dists):
    wheel, sdist = dists
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in WHEEL_FILES:
        assert f in names, f
    assert not any(n.startswith(("tests/", "urdf/")) for n in names)  # no stray top level
    assert any(n.endswith("/LICENSE") and ".dist-info/" in n for n in names)  # the licence
    with tarfile.open(sdist) as tar:
        top = tar.getnames()[0].split("/")[0]
        snames = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
        for f in SDIST_FILES:
            assert f in snames, f
        shipped = tar.extractfile(f"{top}/urdf/qm_pin.urdf").read().decode()
    assert shipped == generate_urdf()


def test_installed_wheel_validates_from_another_folder(dists, tmp_path):
    wheel, _ = dists
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)])
    py = venv / "bin" / "python"
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                                     "['purelib'])"]).stdout.strip())
    deps = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    # the dependencies' own .pth hooks (pin's cmeel.pth puts its prefix on sys.path), but
    # not the editable install of qm-pin itself
    hooks = [line for d in deps for pth in sorted(Path(d).glob("*.pth"))
             if "qm_pin" not in pth.name for line in pth.read_text().splitlines()]
    (site / "zz_qm_pin_test_deps.pth").write_text("\n".join([*deps, *hooks]) + "\n")
    env = _clean_env()
    _run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)],
         env=env)
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = _run([str(py), "-c", "import qm_pin, ocp, importlib.resources as r, sys; "
                  "print(qm_pin.__file__); print(r.files('ocp').joinpath('riccati.c').is_file());"
                  "print(r.files('qm_pin').joinpath('model/pincasadi/generator.cpp').is_file());"
                  "from qm_pin.model.urdf import shipped_urdf_path; print(shipped_urdf_path())"],
                 cwd=work, env=env).stdout.split()
    assert where[0].startswith(str(venv)), where  # the installed wheel, not the checkout
    assert where[1:3] == ["True", "True"]
    assert where[3].startswith(str(venv)) and where[3].endswith("share/qm-pin/urdf/qm_pin.urdf")
    res = _run([str(venv / "bin" / "qm-pin"), "validate", "--samples", "50"], cwd=work, env=env)
    assert "PASS" in res.stdout and "rnea: inverse dynamics" in res.stdout
    # `qm-pin urdf` of an installed package prints the URDF, or writes it where --out says
    res = _run([str(venv / "bin" / "qm-pin"), "urdf"], cwd=work, env=env)
    assert res.stdout == generate_urdf() and not (work / "qm_pin.urdf").exists()
    _run([str(venv / "bin" / "qm-pin"), "urdf", "--out", "qm_pin.urdf"], cwd=work, env=env)
    assert (work / "qm_pin.urdf").read_text() == generate_urdf()
    res = _run([str(venv / "bin" / "qm-pin"), "--version"], cwd=work, env=env)
    assert res.stdout.strip() == f"qm-pin {_project_version()}"
