"""qm_pin.infra.compile.Background and EXACT_FLAGS: a Function answers at once on CasADi's virtual
machine while a detached process builds its library, and the library computes the same
numbers bit for bit, so where a Function ran never changes a result.

Each test uses its own empty cache folder (QM_PIN_CACHE_DIR); the builds run in real
detached processes.  Waits are bounded (a build that never comes fails the test), never
timed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import generated_vehicle
from qm_pin.infra import compile as C
from qm_pin.model.multibody import Multibody
from qm_pin.model.pincasadi import parse_model

pytestmark = pytest.mark.skipif(C.compiler() is None, reason="no C compiler (gcc or cc)")
REPO = Path(__file__).resolve().parents[1]
SEED = 20261221
#: Bound on the wait for one background build (they take seconds).
BUILD_WAIT_S = 300.0


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A new, empty cache folder, and the optimisers' in-memory Functions forgotten before
    and after: those of another folder (an earlier test's) would hide what this one holds."""
    from ocp.memo import forget_all

    folder = tmp_path / "cache"
    monkeypatch.setenv("QM_PIN_CACHE_DIR", str(folder))
    forget_all()
    yield folder
    forget_all()


def _function(name: str = "mb_check", n: int = 6) -> ca.Function:
    """The generated vehicle's ABA and its Jacobian through the free-flyer retraction, mapped
    over n states (sin, cos, sqrt, divisions, sums: what the optimisers' graphs are made of)."""
    from qm_pin.model.lie import integrate

    body = Multibody(parse_model(generated_vehicle.urdf()))
    q, v, tau, dq = (ca.SX.sym(k, size) for k, size in (("q", body.nq), ("v", body.nv),
                                                         ("tau", body.nv), ("dq", body.nv)))
    a = body.aba(integrate(q, dq), v, tau)
    f = ca.Function("f", [q, v, tau, dq], [a, ca.jacobian(a, ca.vertcat(dq, v, tau))])
    Q, V, T, D = (ca.MX.sym(k, size, n) for k, size in (("Q", body.nq), ("V", body.nv),
                                                         ("T", body.nv), ("D", body.nv)))
    A, J = f.map(n)(Q, V, T, D)
    return ca.Function(name, [Q, V, T, D], [A, J, ca.sum2(A)])


def _inputs(f: ca.Function, rng) -> list[np.ndarray]:
    ins = [rng.normal(size=f.size_in(i)) for i in range(f.n_in())]
    ins[0][3:7] /= np.linalg.norm(ins[0][3:7], axis=0)           # unit quaternions
    return ins


def _outputs(f: ca.Function, ins) -> list[np.ndarray]:
    return [np.array(o) for o in f(*ins)]


def _wait(predicate, what: str) -> None:
    deadline = time.monotonic() + BUILD_WAIT_S
    while not predicate():
        assert time.monotonic() < deadline, f"{what} did not happen within {BUILD_WAIT_S} s"
        time.sleep(0.2)


def test_exact_flags_give_the_virtual_machines_results_bit_for_bit(cache):
    f = _function()
    lib = C.compiled(f, "exact", C.EXACT_FLAGS)
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        ins = _inputs(f, rng)
        for got, want in zip(_outputs(lib, ins), _outputs(f, ins)):
            assert np.array_equal(got, want)


def test_background_serves_the_virtual_machine_then_the_library(cache):
    f = _function()
    first = C.Background(f, "bg")
    assert first.function is f and not first.compiled and first.started
    _wait(first.poll, "the background build")
    assert first.compiled and first.function is not f
    ins = _inputs(f, np.random.default_rng(SEED))
    for got, want in zip(_outputs(first.function, ins), _outputs(f, ins)):
        assert np.array_equal(got, want)
    again = C.Background(f, "bg")           # a later run: the library at once, nothing started
    assert again.compiled and not again.started
    leftovers = [p.name for p in (cache / "compiled").iterdir()
                 if p.suffix not in (".so", ".lock", ".json")]
    assert not leftovers, leftovers


def test_index_finds_a_library_without_its_graph(cache):
    f = _function()
    assert C.indexed("structure A") is None
    C.record_index("structure A", f, "ix")
    assert C.indexed("structure A") is None          # recorded, not built yet
    C.compiled(f, "ix", C.EXACT_FLAGS)
    found = C.indexed("structure A")
    assert found is not None and found.name() == f.name()
    assert C.indexed("structure B") is None
    ins = _inputs(f, np.random.default_rng(SEED))
    for got, want in zip(_outputs(found, ins), _outputs(f, ins)):
        assert np.array_equal(got, want)


def test_failed_background_build_is_noted_once_and_not_retried(cache, tmp_path, monkeypatch,
                                                              capfd):
    bad = tmp_path / "badcc"
    bad.write_text("#!/bin/sh\necho 'bad compiler: no luck' >&2\nexit 1\n")
    bad.chmod(0o755)
    monkeypatch.setenv("CC", str(bad))
    f = _function("mb_fail", 2)
    first = C.Background(f, "fail")
    assert first.started
    name = C.library_name(f, "fail", C.EXACT_FLAGS)
    marker = cache / "compiled" / (name + C.FAILED_SUFFIX)
    _wait(marker.exists, "the failure marker")
    assert "no luck" in marker.read_text()
    capfd.readouterr()
    second = C.Background(f, "fail")
    assert second.function is f and not second.started
    C.Background(f, "fail")
    err = capfd.readouterr().err
    assert err.count("a background build of") == 1 and "virtual machine" in err, err
    monkeypatch.delenv("CC")
    C.compiled(f, "fail", C.EXACT_FLAGS)             # a foreground build clears the marker
    assert not marker.exists()


_SCRIPT = textwrap.dedent("""
    import os, signal, sys, time
    sys.path.insert(0, sys.argv[1])
    import test_compile_background as T
    from qm_pin.infra import compile as C, interrupt
    f = T._function(sys.argv[3], 12)
    with interrupt.handling_signals():
        try:
            b = C.Background(f, "signal")
            assert b.started
            print(interrupt._DETACHED[-1].pid, flush=True)
            if sys.argv[2] == "interrupt":      # once the builder's gcc runs
                deadline = time.monotonic() + 120
                while not T._compiler_running(os.environ["QM_PIN_TEST_TOKEN"]):
                    assert time.monotonic() < deadline, "no compiler started"
                    time.sleep(0.01)
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(5)
        except interrupt.Interrupted:
            sys.exit(130)
""")


def _alive(token: str) -> list[str]:
    """'pid command' of the live (not zombie) processes whose environment holds ``token``."""
    needle = f"QM_PIN_TEST_TOKEN={token}".encode()
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if needle in (entry / "environ").read_bytes().split(b"\0"):
                    stat = (entry / "stat").read_text()
                    if stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X"):
                        found.append(f"{entry.name} {stat.split('(', 1)[1].split(')')[0]}")
            except OSError:
                continue
    return found


def _compiler_running(token: str) -> bool:
    return any(p.split()[1] in ("gcc", "cc", "cc1", "as", "ld", "collect2") for p in
               _alive(token))


@pytest.mark.parametrize("how", ["exit", "interrupt"])
def test_build_outlives_a_normal_exit_and_stops_with_an_interrupted_one(cache, how):
    token = uuid.uuid4().hex
    env = dict(os.environ, QM_PIN_TEST_TOKEN=token)
    name = f"mb_{how}"
    proc = subprocess.run([sys.executable, "-c", _SCRIPT, str(Path(__file__).parent), how,
                           name], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == (0 if how == "exit" else 130), proc.stderr
    folder = cache / "compiled"
    stamps = lambda: [p for p in folder.glob(f"{name}_*.so.stamp.json")]  # noqa: E731
    if how == "exit":
        _wait(stamps, "the library after its parent exited")
        _wait(lambda: not _alive(token), "the end of the builder")
    else:
        deadline = time.monotonic() + 10.0     # the group gets SIGTERM, then SIGKILL
        while _alive(token) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(token), "a builder or its compiler outlived the interrupted run"
        assert not stamps()
        left = [p.name for p in folder.iterdir() if p.suffix not in (".lock",)]
        assert not left, f"left in the cache: {left}"


# ----------------------------------------------------------------------- the optimisers
def _paper_problem():
    from ocp import canonical

    return canonical(knots=10)


def test_gn_background_gives_the_iterates_of_the_virtual_machine_and_of_the_library(cache):
    from ocp import gauss_newton as G
    from ocp import solve

    pb = _paper_problem()
    vm = solve(pb, "gn", compile_c=False)
    first = solve(pb, "gn", compile_c="background")
    _wait(lambda: not G.gn_functions(pb, "background").pending, "gn's background build")
    later = solve(pb, "gn", compile_c="background")
    assert vm.success and first.iterations == vm.iterations == later.iterations
    for sol in (first, later):
        assert np.array_equal(sol.X, vm.X) and np.array_equal(sol.U, vm.U)
    G._FUNCTIONS.clear()            # a new process: the libraries are found by the index
    again = G.gn_functions(pb, "background")
    assert not again.pending and again.step.is_a("External")


class _Later:
    """A background build that is ready at its ``n``-th poll."""

    def __init__(self, vm, lib, n):
        self.vm, self.lib, self.n = vm, lib, n
        self.function = vm

    def poll(self):
        self.n -= 1
        if self.n <= 0:
            self.function = self.lib
        return self.n <= 0


def test_gn_goes_on_in_the_library_when_it_appears_mid_solve(cache):
    from ocp import gauss_newton as G
    from ocp import solve

    pb = _paper_problem()
    vm = G.gn_functions(pb, False)
    lib = G.gn_functions(pb, True)
    ref = solve(pb, "gn", fns=vm)
    assert ref.iterations > 6
    pending = (_Later(vm.step, lib.step, 5), _Later(vm.rollout, lib.rollout, 5))
    mixed = solve(pb, "gn", fns=G.GnFunctions(vm.step, vm.rollout, pending))
    assert pending[0].n < 0                  # switched, then went on
    assert mixed.iterations == ref.iterations
    assert np.array_equal(mixed.X, ref.X) and np.array_equal(mixed.U, ref.U)


def test_optimize_refuses_an_unknown_compile_mode(tmp_path):
    from ocp.run import optimize
    from qm_pin.infra.errors import InputError

    with pytest.raises(InputError, match="compile_c must be True, False or 'background'"):
        optimize(_paper_problem(), out_dir=tmp_path / "o", compile_c="sometimes")
    assert not (tmp_path / "o").exists()


def test_summary_is_the_same_whether_the_first_run_compiled_or_not(cache, tmp_path):
    """The command's outputs on an empty cache (virtual machine, build started) and once the
    build is done are the same but for the solve time."""
    from ocp.run import optimize

    pb = _paper_problem()
    optimize(pb, "gn", tmp_path / "first", html=False)
    from ocp import gauss_newton as G

    _wait(lambda: not G.gn_functions(pb, "background").pending, "gn's background build")
    optimize(pb, "gn", tmp_path / "second", html=False)
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("first",
                                                                             "second"))
    a.pop("solve_time_s"), b.pop("solve_time_s")
    assert a == b
