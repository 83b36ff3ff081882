"""Without a C compiler the default paths run uncompiled and give the same results.

Kernels: the numpy counterparts of ``ocp/riccati.c`` (:mod:`ocp.riccati_numpy`),
``ocp/csolver/csolver.c`` (:mod:`ocp.csolver.kernels_numpy`) and the batch metrics
(:func:`qm_pin.sim.metrics_c.numpy_metrics`) against the C at seeded random data (skipped
where there is no compiler: no C to compare with).

Commands: the README's main command (``qm-pin validate && qm-pin simulate``), ``qm-pin
optimize`` (canonical problem: gn; ``--problem demining``: csolver), ``qm-pin mpc`` and a
small ``qm-pin study`` run in subprocesses whose PATH holds no compiler at all (an empty
folder; CC and CXX unset) and whose cache folder is new and empty.  Their figures are
checked against the ones the documentation states for the compiled runs (README:
tracking table, canonical problem, demining, MPC table; at their printed digits) and the
study's rows against the same rows computed here on the default path; each command says
once, on one line, that it runs uncompiled; so does a URDF vehicle (Borinot).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from ocp import riccati_numpy
from ocp.csolver import kernels_numpy
from ocp.riccati import RiccatiSolver, stage_length
from qm_pin.infra.compile import NO_COMPILER_NOTE, compiler

REPO = Path(__file__).resolve().parents[1]
needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler: no C to compare with")


# ------------------------------------------------------------------------- kernels vs C
def _lq_data(rng: np.random.Generator, N: int, nx: int, nu: int, indefinite_at: int = -1):
    """Stage blocks (N, L) and the terminal block of a random LQ problem (column-major)."""
    stage = np.zeros((N, stage_length(nx, nu)))
    for k in range(N):
        A = np.eye(nx) + 0.1 * rng.standard_normal((nx, nx))
        B = 0.1 * rng.standard_normal((nx, nu))
        J = rng.standard_normal((nx + nu + 3, nx + nu))
        H = J.T @ J
        R = -np.eye(nu) if k == indefinite_at else H[nx:, nx:]
        stage[k] = np.concatenate([A.T.ravel(), B.T.ravel(), 0.01 * rng.standard_normal(nx),
                                   H[:nx, :nx].T.ravel(), H[nx:, :nx].T.ravel(), R.T.ravel(),
                                   rng.standard_normal(nx), rng.standard_normal(nu), [1.0]])
    J = rng.standard_normal((nx + 2, nx))
    term = np.concatenate([(J.T @ J).T.ravel(), rng.standard_normal(nx), [0.5]])
    return stage, term


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


@needs_cc
@pytest.mark.parametrize("N, nx, nu", [(50, 16, 6), (7, 3, 2), (25, 12, 4)])
def test_numpy_riccati_equals_riccati_c(N, nx, nu):
    rng = np.random.default_rng(N * 100 + nx)
    for mu in (1e-9, 1e-3):
        stage, term = _lq_data(rng, N, nx, nu)
        c = RiccatiSolver(N, nx, nu)
        assert c.solve(stage, term, mu) == 0
        dX, dU, work = np.zeros_like(c.dX), np.zeros_like(c.dU), np.zeros_like(c.work)
        assert riccati_numpy.gn_riccati(N, nx, nu, stage, term, mu, dX, dU, work) == 0
        gains = N * (nu * nx + nu)   # K_k then k_k: csolver's forward pass reads the K_k
        assert _rel(dX, c.dX) < 1e-12 and _rel(dU, c.dU) < 1e-12
        assert _rel(work[:gains], c.work[:gains]) < 1e-12
        ru, pi = np.zeros((N, nu)), np.zeros((N, nx))
        riccati_numpy.gn_stationarity(N, nx, nu, stage, term, ru, pi)
        assert _rel(ru, c.stationarity(stage, term)) < 1e-12
        assert _rel(pi, c.costates) < 1e-12


@needs_cc
def test_numpy_riccati_reports_the_same_indefinite_stage():
    N, nx, nu = 12, 5, 3
    stage, term = _lq_data(np.random.default_rng(3), N, nx, nu, indefinite_at=4)
    c = RiccatiSolver(N, nx, nu)
    w = np.zeros_like(c.work)
    code = riccati_numpy.gn_riccati(N, nx, nu, stage, term, 1e-9, c.dX.copy(), c.dU.copy(), w)
    assert code == c.solve(stage, term, 1e-9) == 5      # k + 1 of the stage
    stage, term = _lq_data(np.random.default_rng(4), N, nx, nu)
    stage[6, 0] = np.nan           # NaN in A_6: P_6, then Q_uu of stage 5 are NaN: code 6
    code = riccati_numpy.gn_riccati(N, nx, nu, stage, term, 1e-9, c.dX.copy(), c.dU.copy(), w)
    assert code == c.solve(stage, term, 1e-9) == 6


@needs_cc
@pytest.mark.parametrize("m", [1, 9])
def test_numpy_condensing_and_costates_equal_csolver_c(m):
    from ocp.csolver.functions import clib

    lib = clib()
    rng = np.random.default_rng(m)
    N, nx, nu = 20, 16, 6
    L = stage_length(nx, nu)
    off_C = L + m
    stage = rng.standard_normal((N, off_C + m * (nx + nu) + 4))
    sig, w = rng.uniform(0, 5, (N, m)), rng.standard_normal((N, m))
    sig[3], w[3] = 0.0, 0.0                        # rows skipped by both: even an inf
    stage[3, off_C] = np.inf                       # in them changes nothing
    cond0 = rng.standard_normal((N, L))
    cond_c, cond_np = cond0.copy(), cond0.copy()
    lib.cs_condense(N, nx, nu, m, stage, stage.shape[1], off_C, sig, w, cond_c, L)
    kernels_numpy.cs_condense(N, nx, nu, m, stage, stage.shape[1], off_C, sig, w, cond_np, L)
    assert np.all(np.isfinite(cond_c)) and _rel(cond_np - cond0, cond_c - cond0) < 1e-12
    gx, gu, piN = rng.standard_normal((N, nx)), rng.standard_normal((N, nu)), rng.normal(size=nx)
    out_c = np.zeros((N, nx)), np.zeros((N, nu))
    out_np = np.zeros((N, nx)), np.zeros((N, nu))
    lib.cs_costates(N, nx, nu, stage, stage.shape[1], gx, gu, piN, *out_c)
    kernels_numpy.cs_costates(N, nx, nu, stage, stage.shape[1], gx, gu, piN, *out_np)
    assert _rel(out_np[0], out_c[0]) < 1e-12 and _rel(out_np[1], out_c[1]) < 1e-12


@needs_cc
def test_numpy_metrics_equal_the_compiled_kernel():
    from qm_pin.sim.layout import RECORD
    from qm_pin.sim.metrics_c import MetricsKernel

    rng = np.random.default_rng(11)
    K = 400
    desired, ee_desired = rng.standard_normal((K, 6)), rng.standard_normal((K, 3))
    compiled_kernel = MetricsKernel(desired, ee_desired)
    numpy_kernel = MetricsKernel(desired, ee_desired, native=False)
    rec = rng.standard_normal((K, RECORD.size))
    q = RECORD.slices["q"]
    rec[:, q.start + 3:q.start + 7] /= np.linalg.norm(rec[:, q.start + 3:q.start + 7], axis=1,
                                                      keepdims=True)
    rec[::7, RECORD.index("W2_min")] = -1.0
    for n, k0, sat in ((K, 25, True), (K - 3, 0, False), (10, 10, True), (1, -2, False)):
        records = np.ascontiguousarray(rec[:n])
        a = numpy_kernel(records, k0, 0.05, 0.2, 0.15, 0.4, sat)
        b = compiled_kernel(records, k0, 0.05, 0.2, 0.15, 0.4, sat)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)      # NaN where both are NaN
    rec[30, q.start] = np.nan                                       # NaN reaches the maxima
    a = numpy_kernel(rec, 5, 0.05, 0.2, 0.15, 0.4, True)
    np.testing.assert_allclose(a, compiled_kernel(rec, 5, 0.05, 0.2, 0.15, 0.4, True),
                               rtol=1e-12, atol=0)
    assert np.isnan(a[0])


# ------------------------------------------------------------------ commands, no compiler
#: The small study of tests/test_studies.py (150 ms runs), 4 rows.
STUDY_ARGS = ["study", "robustness", "--runs", "4", "--seed", "7", "--t-final", "0.15",
              "--vary", "payload=uniform(0,0.02)", "--vary", "motor_lag=uniform(0.005,0.02)",
              "--no-figures", "--no-progress", "--workers", "1"]
COMMANDS = {
    "paper": [["validate"], ["simulate", "--out", "{out}/paper"]],
    "optimize": [["optimize", "--out", "{out}/opt", "--json", "-"]],
    "demining": [["optimize", "--problem", "demining", "--out", "{out}/dem", "--json", "-"]],
    "mpc": [["mpc", "--out", "{out}/mpc", "--json", "-"]],
    "study": [[*STUDY_ARGS, "--out", "{out}/study"]],
    "urdf": [["optimize", "--vehicle", "borinot", "--out", "{out}/borinot"]],
}


def _env(tmp: Path) -> dict:
    """The test's environment without a compiler on PATH, without CC / CXX and qm-pin's own
    variables, with a new empty cache folder."""
    (tmp / "bin").mkdir()
    (tmp / "cache").mkdir()
    env = {k: v for k, v in os.environ.items()
           if k not in ("CC", "CXX", "PATH") and not k.startswith(("QM_PIN_", "DASK_"))}
    env.update(PATH=str(tmp / "bin"), QM_PIN_CACHE_DIR=str(tmp / "cache"),
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    return env


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, list[subprocess.CompletedProcess]]:
    """Every command of COMMANDS (one after another within an entry, as ``&&``; the
    entries at once, sharing the empty cache), without a compiler."""
    tmp = tmp_path_factory.mktemp("nocc")
    env = _env(tmp)

    def chain(steps):
        done = []
        for step in steps:
            args = [a.format(out=tmp / "out") for a in step]
            res = subprocess.run([sys.executable, "-m", "qm_pin.cli", *args], env=env,
                                 cwd=tmp, capture_output=True, text=True, timeout=600)
            done.append(res)
            if res.returncode:
                break
        return done

    with ThreadPoolExecutor(len(COMMANDS)) as pool:
        futures = {name: pool.submit(chain, steps) for name, steps in COMMANDS.items()}
        out = {name: f.result() for name, f in futures.items()}
    out["folder"] = tmp / "out"
    return out


def _ok(res: subprocess.CompletedProcess, note: bool = True) -> None:
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Traceback" not in res.stderr
    if note:  # one line, once per process
        assert res.stderr.count(NO_COMPILER_NOTE) == 1, res.stderr


def test_readme_main_command_without_compiler(runs):
    """`qm-pin validate && qm-pin simulate --out out/paper`: the README's tracking table
    (exact controller, max |error| for t >= 0.1 s)."""
    validate, simulate = runs["paper"]
    _ok(validate, note=False)          # validate compiles nothing
    assert "PASS" in validate.stdout
    _ok(simulate)
    s = json.loads((runs["folder"] / "paper" / "summary.json").read_text())
    stated = {"x": 5.40e-5, "y": 1.26e-4, "z": 4.11e-8, "psi": 1.23e-8, "th1": 5.77e-7,
              "th2": 5.00e-7}
    assert s["status"] == "ok"
    for channel, value in stated.items():   # to the third digit, as printed
        digit = 10.0 ** (np.floor(np.log10(value)) - 2)
        assert s["tracking"][channel]["max"] == pytest.approx(value, abs=digit / 2), channel
    assert (runs["folder"] / "paper" / "results.html").stat().st_size > 0


def test_optimize_canonical_without_compiler(runs):
    """README, canonical problem: gn, 38 iterations, cost 0.0514705, end-effector error
    6.5e-6 m, its KKT certificate."""
    (res,) = runs["optimize"]
    _ok(res)
    s = json.loads(res.stdout)
    assert s["solver"] == "gn" and s["success"] and s["iterations"] == 38
    assert s["cost"] == pytest.approx(0.0514705, abs=5e-8)
    assert s["ee_final_error_m"] == pytest.approx(6.5e-6, abs=5e-8)
    assert s["kkt"]["stationarity"] <= 1e-6


def test_optimize_demining_without_compiler(runs):
    """README, demining: csolver (solver auto), 16 iterations, cost 0.0843913."""
    (res,) = runs["demining"]
    _ok(res)
    s = json.loads(res.stdout)
    assert s["solver"] == "csolver" and s["success"] and s["iterations"] == 16
    assert s["cost"] == pytest.approx(0.0843913, abs=5e-8)


def test_mpc_without_compiler(runs):
    """README's MPC table, nominal plant: end-effector error 1.25 mm max, 0.51 mm at T,
    0.022 mm after the hold."""
    (res,) = runs["mpc"]
    _ok(res)
    s = json.loads(res.stdout)
    assert s["status"] == "ok"
    assert s["ee_error_m"]["max"] * 1e3 == pytest.approx(1.25, abs=0.005)
    assert s["ee_error_m"]["final"] * 1e3 == pytest.approx(0.51, abs=0.005)
    assert s["ee_error_hold_m"]["final"] * 1e3 == pytest.approx(0.022, abs=0.0005)


def test_study_without_compiler_gives_the_rows_of_the_default_path(runs):
    from qm_pin.studies import StudyDefinition, load_results, parse_factor
    from qm_pin.studies.runner import run_chunk

    (res,) = runs["study"]
    _ok(res)   # the one worker process computes (and says so on the inherited stderr)
    df = load_results(runs["folder"] / "study").sort_values("row")
    defn = StudyDefinition(kind="robustness", runs=4, seed=7, scenario={"t_final": 0.15},
                           factors=(parse_factor("payload=uniform(0,0.02)"),
                                    parse_factor("motor_lag=uniform(0.005,0.02)")))
    here = run_chunk(defn.kind, defn.scenario, defn.rows(range(4)))
    assert list(df["row"]) == [r["row"] for r in here] == [0, 1, 2, 3]
    columns = [c for c in df.columns if c.startswith(("track_", "ee_error", "max_rotor"))]
    assert len(columns) == 15
    for c in columns:
        np.testing.assert_allclose(df[c].to_numpy(), [r[c] for r in here], rtol=1e-6,
                                   atol=1e-12, err_msg=c)
    assert list(df["status"]) == [r["status"] for r in here]


def test_urdf_vehicle_without_compiler_answers_uncompiled(runs):
    """A URDF vehicle needs no compiler (its dynamics are qm_pin.model.multibody's, no generator):
    Borinot's canonical reach runs uncompiled to the optimum of the compiled command (32
    iterations, cost 0.444086: the README's figures), with the one note line."""
    (res,) = runs["urdf"]
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and NO_COMPILER_NOTE in lines[0], res.stderr
    summary = json.loads((runs["folder"] / "borinot" / "summary.json").read_text())
    assert summary["success"] and summary["iterations"] == 32
    assert summary["cost"] == pytest.approx(0.444086, abs=5e-7)
