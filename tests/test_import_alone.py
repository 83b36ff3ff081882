"""Every module of qm_pin and ocp imports alone in a fresh interpreter (no hidden order or
cycle that only a previous import resolves).

About 35 s on the shared 2-core machine (two at a time): each of the ~55 fresh interpreters
loads casadi and pinocchio; there is no cheaper way to prove a module imports alone.
"""

from __future__ import annotations

import os
import pkgutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _modules() -> list[str]:
    names = []
    for package in ("qm_pin", "ocp"):
        names.append(package)
        for info in pkgutil.walk_packages([str(ROOT / package)], prefix=f"{package}."):
            if not info.name.rsplit(".", 1)[-1] == "__main__":
                names.append(info.name)
    return names


def _import(name: str) -> tuple[str, int, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, "-c", f"import {name}"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120)
    return name, res.returncode, res.stderr.strip().splitlines()[-1] if res.stderr.strip() else ""


def test_every_module_imports_alone():
    names = _modules()
    assert "ocp.vehicle" in names and "qm_pin.thrusters" in names and len(names) > 30
    with ThreadPoolExecutor(max_workers=2) as pool:
        failures = [(n, err) for n, rc, err in pool.map(_import, names) if rc != 0]
    assert not failures, failures
