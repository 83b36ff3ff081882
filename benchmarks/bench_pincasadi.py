"""Cost of the Pinocchio-CasADi Functions (qm_pin.model.pincasadi) against the pin bindings.

    python benchmarks/bench_pincasadi.py [--states K] [--repeat R] [--rebuild]

For the paper's vehicle and Borinot, per evaluation (microseconds):

* ``pin.aba`` (and ``pin.computeABADerivatives``) called from Python, one state per call;
* the generated ``aba`` (and its AD Jacobian d a / d(dq, v, tau)) as an SX Function
  (CasADi's virtual machine) and compiled to C (CasADi codegen, ``gcc -O3 -march=native``,
  loaded with ``casadi.external``), one state per call from Python;
* batched: K states in one call of ``map(K)`` of the compiled Function, against a Python loop
  of pin calls over the same K states.

Also the time to generate the Functions of a URDF (one generator run) and to compile the
C code, and the build of the generator itself: the figure cached at its build, or measured
afresh (wall time and peak memory of the compiler) with ``--rebuild`` into a temporary cache.
Best of R repeats; the machine is printed with the table.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from qm_pin.model.pincasadi import PinFunctions, build, paper_vehicle_functions, pinocchio_functions
from qm_pin.validation.pincasadi_engine import aba_derivatives, draw_states
from qm_pin.model.pincasadi.vehicles import BORINOT_EE, borinot_urdf

from machine import machine  # benchmarks/machine.py




def best(fn, repeat: int) -> float:
    """Best wall time of ``fn()`` over ``repeat`` runs, s."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def compile_c(fun: ca.Function, folder: Path) -> tuple[ca.Function, float]:
    """``fun`` compiled to a shared library (codegen + gcc -O3 -march=native); (f, seconds)."""
    c_file = f"{fun.name()}.c"
    t0 = time.perf_counter()
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        fun.generate(c_file)
    finally:
        os.chdir(cwd)
    so = folder / f"{fun.name()}.so"
    subprocess.run(["gcc", "-O3", "-march=native", "-fPIC", "-shared", str(folder / c_file),
                    "-o", str(so)], check=True)
    return ca.external(fun.name(), str(so)), time.perf_counter() - t0


def per_call(fun, args: list[tuple], repeat: int) -> float:
    """Microseconds per call of ``fun(*a)`` over the argument tuples."""
    return best(lambda: [fun(*a) for a in args], repeat) / len(args) * 1e6


def bench_vehicle(label: str, f: PinFunctions, K: int, repeat: int,
                  tmp: Path) -> tuple[list[tuple], str]:
    """Rows (label, what, microseconds per state) for one vehicle, and the C compile times."""
    model, data = f.model, f.model.createData()
    s = draw_states(model, K, np.random.default_rng(0))
    q, v, tau = s["q"], s["v"], s["tau"]
    states = list(zip(q, v, tau))
    few = states[:min(K, 200)]
    der = aba_derivatives(f)
    aba_c, t_aba = compile_c(ca.Function(f"aba_{label}", f.aba.sx_in(), f.aba.call(
        f.aba.sx_in())), tmp)
    der_c, t_der = compile_c(ca.Function(f"abader_{label}", der.sx_in(),
                                         der.call(der.sx_in())), tmp)
    aba_map, der_map = aba_c.map(K), der_c.map(K)
    rows = [
        (label, "pin.aba, Python call", per_call(lambda *a: pin.aba(model, data, *a), states,
                                                 repeat)),
        (label, "aba SX Function (VM), Python call", per_call(f.aba, few, repeat)),
        (label, f"aba SX Function (VM), map over {K} states",
         best(lambda: f.aba.map(K)(q.T, v.T, tau.T), repeat) / K * 1e6),
        (label, "aba compiled C, Python call", per_call(aba_c, few, repeat)),
        (label, f"aba compiled C, map over {K} states",
         best(lambda: aba_map(q.T, v.T, tau.T), repeat) / K * 1e6),
        (label, "pin.computeABADerivatives, Python call",
         per_call(lambda *a: pin.computeABADerivatives(model, data, *a), states, repeat)),
        (label, "aba AD Jacobian compiled C, Python call", per_call(der_c, few, repeat)),
        (label, f"aba AD Jacobian compiled C, map over {K} states",
         best(lambda: der_map(q.T, v.T, tau.T), repeat) / K * 1e6),
    ]
    return rows, f"{label}: aba {t_aba:.2f} s, aba Jacobian {t_der:.2f} s"


def generation_seconds(urdf_xml: str, frames: tuple[str, ...]) -> float:
    """Wall time of generating (not loading) the Functions of one URDF, s."""
    with tempfile.TemporaryDirectory() as d:
        old = os.environ.get("QM_PIN_CACHE_DIR")
        exe = build.generator()
        os.environ["QM_PIN_CACHE_DIR"] = d
        try:
            folder = Path(d) / exe.parent.name
            folder.mkdir()
            (folder / build.EXECUTABLE).symlink_to(exe)
            t0 = time.perf_counter()
            pinocchio_functions(urdf_xml, "free-flyer", frames)
            return time.perf_counter() - t0
        finally:
            if old is None:
                os.environ.pop("QM_PIN_CACHE_DIR")
            else:
                os.environ["QM_PIN_CACHE_DIR"] = old


def generator_build(rebuild: bool) -> str:
    """Build time of the generator: measured now (--rebuild) or the figure cached at build."""
    if not rebuild:
        exe = build.generator()
        rec = exe.parent / "build_seconds.txt"
        figure = rec.read_text().strip() + " s" if rec.is_file() else "unknown"
        return f"generator build (cached at {exe.parent}): {figure}; --rebuild to measure"
    with tempfile.TemporaryDirectory() as d:
        os.environ["QM_PIN_CACHE_DIR"] = d
        t0 = time.perf_counter()
        build.generator()
        wall = time.perf_counter() - t0
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        del os.environ["QM_PIN_CACHE_DIR"]
    return (f"generator build ({build._opt_level()}): {wall:.0f} s wall, peak compiler memory "
            f"{peak_mb:.0f} MB")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=1000, help="batch size K (default 1000)")
    ap.add_argument("--repeat", type=int, default=5, help="best of R runs (default 5)")
    ap.add_argument("--rebuild", action="store_true", help="measure a fresh generator build")
    args = ap.parse_args(argv)
    build_line = generator_build(args.rebuild)
    from qm_pin.model.robot import load_robot

    paper = paper_vehicle_functions()
    borinot = pinocchio_functions(borinot_urdf(), "free-flyer", (BORINOT_EE,))
    gen = {"paper": generation_seconds(load_robot().urdf_xml, ("ee",)),
           "Borinot": generation_seconds(borinot_urdf().read_text(), (BORINOT_EE,))}
    with tempfile.TemporaryDirectory() as d:
        rows_p, c_p = bench_vehicle("paper", paper, args.states, args.repeat, Path(d))
        rows_b, c_b = bench_vehicle("Borinot", borinot, args.states, args.repeat, Path(d))
    print(f"Pinocchio-CasADi Functions vs pin bindings on {machine()}; "
          f"pin {pin.__version__}, casadi {ca.__version__}")
    print(build_line)
    print("generating the Functions of a URDF (one generator run): "
          + ", ".join(f"{k} {t:.2f} s" for k, t in gen.items()))
    print(f"C code generation + gcc -O3 -march=native: {c_p}; {c_b}")
    print()
    print("| vehicle | evaluation | us per state |\n|---|---|---|")
    for label, what, us in rows_p + rows_b:
        print(f"| {label} | {what} | {us:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
