"""qm_pin.model.pincasadi: Pinocchio's algorithms as CasADi Functions, built from pip wheels.

Tests that need the C++ generator carry the ``generator`` mark (tests/conftest.py): left out
of a plain ``pytest`` run, run by ``pytest -m generator``.  They skip (with the reason) when no
compiler or header is found, unless QM_PIN_REQUIRE_PINCASADI=1 (CI), where they must run.
The first one builds the generator (minutes, once per cache).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from qm_pin.model.actuation import wrench_from_speeds_squared
from qm_pin.cli import main
from qm_pin.infra.errors import ModelError
from qm_pin.model.params import TABLE_II
from qm_pin.model.pincasadi import build
from qm_pin.model.thrusters import allocation_matrix, borinot_layout, paper_layout


def _require_generator() -> None:
    try:
        build.toolchain()
    except build.PinCasadiUnavailable as exc:
        if os.environ.get("QM_PIN_REQUIRE_PINCASADI") == "1":
            pytest.fail(f"QM_PIN_REQUIRE_PINCASADI=1 but {exc}")
        pytest.skip(str(exc))


@pytest.fixture(scope="module")
def paper_funcs():
    _require_generator()
    from qm_pin.model.pincasadi import paper_vehicle_functions

    return paper_vehicle_functions(TABLE_II, ("ee",))


@pytest.fixture(scope="module")
def borinot_funcs():
    _require_generator()
    from qm_pin.model.pincasadi import pinocchio_functions
    from qm_pin.model.pincasadi.vehicles import BORINOT_EE, borinot_urdf

    return pinocchio_functions(borinot_urdf(), "free-flyer", (BORINOT_EE,))


# ----------------------------------------------------------------- toolchain (no compiler)
def test_missing_urdf_header_is_named_with_its_package(tmp_path, monkeypatch):
    prefix = tmp_path / "cmeel.prefix"
    (prefix / "include" / "pinocchio" / "autodiff").mkdir(parents=True)
    (prefix / "include" / "pinocchio" / "autodiff" / "casadi.hpp").write_text("")
    monkeypatch.setattr(build, "find_cmeel_prefix", lambda: prefix)
    with pytest.raises(build.PinCasadiUnavailable) as exc:
        build.toolchain()
    msg = str(exc.value)
    assert "urdf_model/model.h" in msg and "cmeel-urdfdom-headers" in msg
    assert "boost/version.hpp" in msg and "libpinocchio_parsers.so" in msg
    assert "pinocchio/autodiff/casadi.hpp" not in msg


def test_missing_compiler_is_named(monkeypatch):
    monkeypatch.setattr(build, "find_compiler", lambda: None)
    with pytest.raises(build.PinCasadiUnavailable, match="C\\+\\+ compiler"):
        build.toolchain()


def test_cli_without_compiler_says_what_is_missing(monkeypatch, capsys):
    monkeypatch.setattr(build, "find_compiler", lambda: None)
    assert main(["validate", "--engine", "pinocchio-casadi", "--samples", "5"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("qm-pin: error: cannot build the Pinocchio-CasADi generator")
    assert "apt-get install g++" in err and "Traceback" not in err


def test_compile_definitions_come_from_pinocchio_cmake():
    prefix = build.find_cmeel_prefix()
    if prefix is None or not build._targets_file(prefix).is_file():
        pytest.skip("pinocchioTargets.cmake not installed")
    defs = build.compile_definitions(prefix)
    assert "PINOCCHIO_WITH_URDFDOM" in defs and "BOOST_MPL_LIMIT_LIST_SIZE=30" in defs
    assert not any("$<" in d or d == "PINOCCHIO_WITH_COLLISION" for d in defs)


def test_generator_key_follows_source_and_flags(tmp_path, monkeypatch):
    tc = build.Toolchain("/usr/bin/true", tmp_path, tmp_path, (tmp_path,), ("A=1",))
    monkeypatch.setattr(build, "_compiler_version", lambda c: "cc 1")
    src = tmp_path / "gen.cpp"
    src.write_text("int main() {}\n")
    monkeypatch.setattr(build, "GENERATOR_SOURCE", src)
    k0 = build.generator_key(tc, "-O1")
    assert build.generator_key(tc, "-O1") == k0
    assert build.generator_key(tc, "-O2") != k0
    src.write_text("int main() { return 0; }\n")
    assert build.generator_key(tc, "-O1") != k0


def test_failed_build_names_the_error_and_is_not_retried(tmp_path, monkeypatch):
    count = tmp_path / "count"
    cxx = tmp_path / "fake-g++"
    cxx.write_text(f"#!/bin/sh\ncase \"$*\" in *-o*) echo x >> {count};; esac\n"
                   "echo 'generator.cpp:1:1: error: boom' >&2\nexit 1\n")
    cxx.chmod(0o755)
    tc = build.Toolchain(str(cxx), tmp_path, tmp_path, (tmp_path,), ())
    monkeypatch.setattr(build, "toolchain", lambda: tc)
    monkeypatch.setenv("QM_PIN_CACHE_DIR", str(tmp_path / "cache"))
    for _ in range(2):
        with pytest.raises(build.PinCasadiBuildError, match="error: boom.*full log"):
            build.generator(verbose=False)
    assert count.read_text().count("x") == 1
    assert not list((tmp_path / "cache").glob("*/" + build.EXECUTABLE))


def test_bad_optimisation_level_is_a_user_error(monkeypatch):
    monkeypatch.setenv("QM_PIN_PINCASADI_OPT", "-march=native")
    with pytest.raises(build.QmPinError, match="QM_PIN_PINCASADI_OPT"):
        build._opt_level()


def test_default_paths_never_import_the_generator():
    code = ("import sys, qm_pin.cli, qm_pin.validation.hand_model, qm_pin.model.dynamics, "
            "qm_pin.model.robot; "
            "print(any(m.startswith('qm_pin.model.pincasadi') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


# ----------------------------------------------------------------------- thruster layouts
def test_paper_layout_gives_the_mixer_wrench(rng):
    p = TABLE_II
    W2 = rng.uniform(0, p.W_max ** 2, 4)
    wrench = allocation_matrix(paper_layout(p)) @ (p.b * W2)
    T, Ta = wrench_from_speeds_squared(p, W2)
    np.testing.assert_allclose(wrench, [0, 0, T, *np.asarray(Ta)], rtol=1e-12, atol=1e-15)


def test_borinot_equal_thrusts_give_pure_lift():
    layout = borinot_layout()
    wrench = allocation_matrix(layout) @ np.full(layout.n, 5.0)
    np.testing.assert_allclose(wrench, [0, 0, 30.0, 0, 0, 0], atol=1e-9)
    assert layout.n == 6 and np.all(layout.f_max > 19.0)  # c_f W_max^2 = 19.2 N


def test_borinot_layout_controls_every_body_axis():
    A = allocation_matrix(borinot_layout())
    assert np.linalg.matrix_rank(A[2:]) == 4  # thrust, roll, pitch, yaw


# ------------------------------------------------------------------- generated Functions
@pytest.mark.generator
def test_functions_match_pin_on_both_vehicles():
    _require_generator()
    from qm_pin.validation.pincasadi_engine import run

    report = run(samples=60, seed=7)
    failed = [c for c in report["checks"] if not c["passed"]]
    assert not failed, failed
    names = " ".join(c["name"] for c in report["checks"])
    assert "Borinot: aba vs pin" in names and "paper: aba vs hand fd" in names
    assert "d aba/d q" in names


def test_aba_inverts_rnea_and_crba_is_symmetric(borinot_funcs, rng):
    f = borinot_funcs
    q = pin.randomConfiguration(f.model, -np.ones(f.nq), np.ones(f.nq))
    v, a = rng.normal(size=f.nv), rng.normal(size=f.nv)
    tau = np.array(f.rnea(q, v, a)).ravel()
    np.testing.assert_allclose(np.array(f.aba(q, v, tau)).ravel(), a, atol=1e-10)
    M = np.array(f.crba(q))
    np.testing.assert_array_equal(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    q1 = np.array(f.integrate(q, v)).ravel()
    np.testing.assert_allclose(np.array(f.difference(q, q1)).ravel(), v, atol=1e-10)


def test_falling_body_accelerates_at_g(borinot_funcs):
    f = borinot_funcs
    q = pin.neutral(f.model)
    a = np.array(f.aba(q, np.zeros(f.nv), np.zeros(f.nv))).ravel()
    np.testing.assert_allclose(a[:3], [0, 0, -9.81], atol=1e-9)  # free fall, level base


def test_functions_are_cached_by_urdf_content(paper_funcs, tmp_path, monkeypatch):
    from qm_pin.model import pincasadi
    from qm_pin.model.robot import load_robot

    exe = build.generator()
    monkeypatch.setenv("QM_PIN_CACHE_DIR", str(tmp_path))  # empty cache, same generator
    (tmp_path / exe.parent.name).mkdir()
    (tmp_path / exe.parent.name / build.EXECUTABLE).symlink_to(exe)
    stamp = exe.with_name(exe.name + ".stamp.json")  # its integrity stamp (qm_pin.infra.cache)
    (tmp_path / exe.parent.name / stamp.name).symlink_to(stamp)
    calls = []
    real_run = pincasadi.run_child  # the generator runs through qm_pin.infra.interrupt.run_child

    def run(cmd, *a, **k):
        if str(cmd[0]).endswith(build.EXECUTABLE):
            calls.append(cmd)
        return real_run(cmd, *a, **k)

    monkeypatch.setattr(pincasadi, "run_child", run)
    xml = load_robot(TABLE_II).urdf_xml
    first = pincasadi.pinocchio_functions(xml, "free-flyer", ("ee",))
    again = pincasadi.pinocchio_functions(xml, "free-flyer", ("ee",))
    assert len(calls) == 1 and again.urdf_sha256 == first.urdf_sha256 == paper_funcs.urdf_sha256
    heavier = xml.replace('<mass value="0.486"', '<mass value="0.972"', 1)
    assert heavier != xml
    other = pincasadi.pinocchio_functions(heavier, "free-flyer", ("ee",))
    assert len(calls) == 2 and other.urdf_sha256 != again.urdf_sha256
    q, z = pin.neutral(again.model), np.zeros(8)
    assert float(other.nle(q, z)[2]) > float(again.nle(q, z)[2]) + 4.0  # + 0.486 g


def test_fixed_root_gives_the_arm_alone(borinot_funcs):
    from qm_pin.model.pincasadi import pinocchio_functions
    from qm_pin.model.pincasadi.vehicles import borinot_urdf

    arm = pinocchio_functions(borinot_urdf(), "fixed")
    assert (arm.nq, arm.nv) == (2, 2)
    ref = pin.buildModelFromUrdf(str(borinot_urdf()))
    q, v, tau = np.array([0.3, -0.2]), np.array([0.1, 0.4]), np.array([0.5, -0.1])
    np.testing.assert_allclose(np.array(arm.aba(q, v, tau)).ravel(),
                               pin.aba(ref, ref.createData(), q, v, tau), rtol=1e-12)


@pytest.mark.generator
def test_bad_inputs_are_user_errors(tmp_path):
    _require_generator()
    from qm_pin.model.pincasadi import pinocchio_functions
    from qm_pin.model.pincasadi.vehicles import borinot_urdf

    with pytest.raises(ModelError, match="cannot read URDF"):
        pinocchio_functions(tmp_path / "missing.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint/></robot>")
    with pytest.raises(ModelError, match="not a usable URDF"):
        pinocchio_functions(bad)
    with pytest.raises(ModelError, match="no frame named 'nope'"):
        pinocchio_functions(borinot_urdf(), frames=("nope",))
    with pytest.raises(ModelError, match="unknown root joint"):
        pinocchio_functions(borinot_urdf(), root="planar")


@pytest.mark.generator
def test_cli_engine_pinocchio_casadi(tmp_path, capsys):
    _require_generator()
    out = tmp_path / "v.json"
    assert main(["validate", "--engine", "pinocchio-casadi", "--samples", "20",
                 "--json", str(out)]) == 0
    assert "Pinocchio-CasADi" in capsys.readouterr().out
    report = json.loads(out.read_text())
    assert report["engine"] == "pinocchio-casadi" and report["passed"]
@pytest.mark.generator
@pytest.mark.parametrize("g", [0.0, 3.7, 24.79])
def test_gravity_of_the_parameters_reaches_the_generated_functions(g):
    """The generator builds its models at Pinocchio's 9.81; a parameter set's g must reach
    aba, rnea and nle (they stayed at 9.81): compared with pin on the model of load_robot(p),
    whose gravity is p.g, and with the hand model."""
    _require_generator()
    from qm_pin.model import newton_euler as NE
    from qm_pin.model.pincasadi import paper_vehicle_functions
    from qm_pin.model.robot import load_robot

    p = TABLE_II.replace(g=g)
    f = paper_vehicle_functions(p, ("ee",))
    model = load_robot(p).model
    data = model.createData()
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = pin.randomConfiguration(model, -np.ones(9), np.ones(9))
        v, a, tau = rng.uniform(-1, 1, (3, 8))
        tau_ref = pin.rnea(model, data, q, v, a)
        assert np.allclose(np.array(f.rnea(q, v, a)).ravel(), tau_ref, atol=1e-10)
        assert np.allclose(np.array(f.rnea(q, v, a)).ravel(),
                           NE.inverse_dynamics_exact(p, q, v, a), atol=1e-10)
        assert np.allclose(np.array(f.nle(q, v)).ravel(), pin.nle(model, data, q, v), atol=1e-10)
        assert np.allclose(np.array(f.aba(q, v, tau)).ravel(), pin.aba(model, data, q, v, tau),
                           rtol=1e-9, atol=1e-9)
    assert np.allclose(f.model.gravity.linear, [0, 0, -g])
