"""The compile cache heals itself (docs/reliability.md, "The compile cache").

Each kind of cached artefact -- a compiled CasADi Function (.so), a compiled C library
(ctypes), the Pinocchio-CasADi generator executable and the serialised Functions it writes --
is corrupted in each way (truncated, garbage, deleted with its stamp left, stamp deleted,
stamped by another version); the next use must rebuild it and give the same result as a clean
run.  Corrupt files are always copies that this process never mapped (truncating a library
that a process has loaded kills that process, whoever owns the cache).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from qm_pin.infra import cache
from qm_pin.infra.compile import compiled, compiled_c_library, compiler
from qm_pin.infra.errors import QmPinError

CORRUPTIONS = ("truncate", "garbage", "delete", "no-stamp", "wrong-version")
REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler (gcc or cc)")


@pytest.fixture(autouse=True)
def _fresh_cache_state(monkeypatch, tmp_path):
    """Each test starts with an empty QM_PIN_CACHE_DIR and no fallback remembered."""
    monkeypatch.setattr(cache, "_FALLBACK", {})
    monkeypatch.setenv("QM_PIN_CACHE_DIR", str(tmp_path / "clean"))


def corrupt(path: Path, how: str, seed: int = 7) -> None:
    """Damage ``path`` (or its stamp) in place, as a crash, a disk or an upgrade would."""
    if how == "truncate":
        with open(path, "r+b") as fh:
            fh.truncate(path.stat().st_size // 2)
    elif how == "garbage":
        size = path.stat().st_size
        path.write_bytes(np.random.default_rng(seed).integers(0, 256, size, np.uint8).tobytes())
    elif how == "delete":
        path.unlink()  # the stamp (the index) stays
    elif how == "no-stamp":
        cache.stamp_path(path).unlink()
    elif how == "wrong-version":
        stamp = cache.stamp_path(path)
        record = json.loads(stamp.read_text())
        record["versions"]["qm_pin"] = "0.0.0-older"
        stamp.write_text(json.dumps(record))
    else:
        raise ValueError(how)


def _copy_cache(src: Path, dst: Path, monkeypatch) -> Path:
    shutil.copytree(src, dst)
    monkeypatch.setenv("QM_PIN_CACHE_DIR", str(dst))
    return dst


def _tiny_function() -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function("qm_heal_tiny", [x], [ca.sin(x) * ca.exp(x[0]) + x[1] * x[2]])


X_TEST = np.array([0.3, -1.2, 2.5])


# ------------------------------------------------------------ compiled CasADi Functions
@pytest.mark.parametrize("how", CORRUPTIONS)
def test_corrupt_compiled_function_is_rebuilt(how, tmp_path, monkeypatch, capfd):
    f = _tiny_function()
    clean = np.array(compiled(f)(X_TEST)).ravel()
    np.testing.assert_allclose(clean, np.array(f(X_TEST)).ravel(), rtol=1e-14)
    root = _copy_cache(tmp_path / "clean", tmp_path / how, monkeypatch)
    (lib,) = (root / "compiled").glob("qm_heal_tiny_*.so")
    corrupt(lib, how)
    capfd.readouterr()
    again = compiled(f)  # fallback=False: a failure to rebuild would raise
    assert isinstance(again, ca.Function) and again.class_name() == "External"
    np.testing.assert_array_equal(np.array(again(X_TEST)).ravel(), clean)
    versions = json.loads(cache.stamp_path(lib).read_text())["versions"]
    assert cache.check(lib, versions) is None and versions["qm_pin"] != "0.0.0-older"
    err = capfd.readouterr().err
    if how != "delete":  # a missing library is an ordinary first build, said nothing about
        assert err.count("\n") == 1 and "rebuilding" in err and lib.name in err


C_SOURCE = "double qm_heal_poly(double x) { return 3.0 * x * x - 2.0 * x + 0.5; }\n"


def _poly(lib) -> float:
    import ctypes

    lib.qm_heal_poly.restype = ctypes.c_double
    lib.qm_heal_poly.argtypes = [ctypes.c_double]
    return lib.qm_heal_poly(1.75)


@pytest.mark.parametrize("how", CORRUPTIONS)
def test_corrupt_c_library_is_rebuilt(how, tmp_path, monkeypatch):
    source = tmp_path / "qm_heal_poly.c"
    source.write_text(C_SOURCE)
    clean = _poly(compiled_c_library(source, ("-O2",)))
    assert clean == 3.0 * 1.75**2 - 2.0 * 1.75 + 0.5
    root = _copy_cache(tmp_path / "clean", tmp_path / how, monkeypatch)
    (lib,) = (root / "compiled").glob("qm_heal_poly_*.so")
    corrupt(lib, how)
    assert _poly(compiled_c_library(source, ("-O2",))) == clean
    assert cache.check(lib, json.loads(cache.stamp_path(lib).read_text())["versions"]) is None


def test_library_that_passes_its_check_but_does_not_load_is_rebuilt(tmp_path, monkeypatch):
    """A stamp written over a bad file (e.g. a library built for another machine) is not
    trusted blindly: the guarded load fails, the library is rebuilt once and works."""
    f = _tiny_function()
    clean = np.array(compiled(f)(X_TEST)).ravel()
    root = _copy_cache(tmp_path / "clean", tmp_path / "restamped", monkeypatch)
    (lib,) = (root / "compiled").glob("qm_heal_tiny_*.so")
    versions = json.loads(cache.stamp_path(lib).read_text())["versions"]
    lib.write_bytes(b"\x7fELF but not really a shared library")
    cache.write_stamp(lib, versions)
    assert cache.check(lib, versions) is None  # the hash check alone would accept it
    np.testing.assert_array_equal(np.array(compiled(f)(X_TEST)).ravel(), clean)


# ------------------------------------------------------------ concurrency
_BUILD_AND_PRINT = textwrap.dedent("""
    import json, sys, casadi as ca, numpy as np
    sys.path.insert(0, sys.argv[1])
    from test_cache_healing import _tiny_function, X_TEST
    from qm_pin.infra.compile import compiled
    print(json.dumps(np.array(compiled(_tiny_function())(X_TEST)).ravel().tolist()))
""")


def test_two_processes_building_at_once_give_equal_results(tmp_path):
    env = {**os.environ, "QM_PIN_CACHE_DIR": str(tmp_path / "shared"),
           "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-c", _BUILD_AND_PRINT, str(Path(__file__).parent)]
    procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1] for o in outs]
    values = [json.loads(o[0]) for o in outs]
    assert values[0] == values[1]
    np.testing.assert_allclose(values[0], np.array(_tiny_function()(X_TEST)).ravel(),
                               rtol=1e-14)
    folder = tmp_path / "shared" / "compiled"
    (lib,) = folder.glob("*.so")
    assert cache.check(lib, json.loads(cache.stamp_path(lib).read_text())["versions"]) is None
    assert not [p.name for p in folder.iterdir() if p.name.startswith(cache.TEMP_MARK)]


def test_temporaries_of_killed_builds_are_removed_by_the_next_build(tmp_path, monkeypatch):
    folder = tmp_path / "clean" / "compiled"
    folder.mkdir(parents=True)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead_pid = int(dead.stdout)  # that process has ended
    old = [folder / f"{cache.TEMP_MARK}{dead_pid}-lib.so.tmp",
           folder / f"{cache.TEMP_MARK}{dead_pid}-functions.abc"]
    young = folder / f"{cache.TEMP_MARK}{dead_pid}-young.so.tmp"
    mine = folder / f"{cache.TEMP_MARK}{os.getpid()}-busy.so.tmp"
    old[0].write_bytes(b"half a library")
    old[1].mkdir()
    (old[1] / "aba.casadi").write_text("half")
    young.write_bytes(b"maybe another machine's build")
    mine.write_bytes(b"this process")
    for path in old + [mine]:
        os.utime(path, (1e9, 1e9))  # 2001
    compiled(_tiny_function())  # a build in that folder
    assert not any(p.exists() for p in old)
    assert young.exists() and mine.exists()


# ------------------------------------------------------------ unusable cache folder
def _unusable(kind: str, tmp_path: Path) -> Path:
    if kind == "a-file":
        (tmp_path / "cachefile").write_text("not a folder")
        return tmp_path / "cachefile"
    if kind == "parent-is-a-file":
        (tmp_path / "plain").write_text("not a folder")
        return tmp_path / "plain" / "cache"
    if kind == "not-creatable":
        return Path("/proc/qm-pin-cache-test/cache")
    if kind == "read-only":
        if os.geteuid() == 0:
            pytest.skip("root writes into read-only folders")
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        return ro / "cache"
    if kind == "compiled-is-a-file":
        (tmp_path / "c").mkdir()
        (tmp_path / "c" / "compiled").write_text("not a folder")
        return tmp_path / "c"
    raise ValueError(kind)


@pytest.mark.parametrize("kind", ["a-file", "parent-is-a-file", "not-creatable", "read-only",
                                  "compiled-is-a-file"])
def test_unusable_cache_folder_falls_back_to_a_private_one(kind, tmp_path, monkeypatch, capfd):
    f = _tiny_function()
    bad = _unusable(kind, tmp_path)
    monkeypatch.setenv("QM_PIN_CACHE_DIR", str(bad))
    capfd.readouterr()
    g = compiled(f)
    np.testing.assert_allclose(np.array(g(X_TEST)).ravel(), np.array(f(X_TEST)).ravel(),
                               rtol=1e-14)
    assert g.class_name() == "External"
    compiled(f)  # the warning is given once per process
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "warning: cache folder" in err and str(bad) in err
    private = cache.usable_root()
    assert private != bad and private.is_dir() and list((private / "compiled").glob("*.so"))


def test_cache_folder_with_missing_parents_is_created_silently(tmp_path, monkeypatch, capfd):
    root = tmp_path / "not" / "there" / "yet"
    monkeypatch.setenv("QM_PIN_CACHE_DIR", str(root))
    capfd.readouterr()
    compiled(_tiny_function())
    assert capfd.readouterr().err == "" and list((root / "compiled").glob("*.so"))


def _read_only(root: Path, monkeypatch) -> None:
    """Make ``root`` behave as a read-only mount (root, who runs CI here, may write anywhere)."""
    real = cache._writable

    def writable(folder: Path):
        inside = folder.resolve() == root.resolve() or root.resolve() in folder.resolve().parents
        return "Read-only file system" if inside else real(folder)

    monkeypatch.setattr(cache, "_writable", writable)


def test_read_only_cache_with_valid_libraries_is_used_as_it_is(tmp_path, monkeypatch, capfd):
    import qm_pin.infra.compile as compile_module

    f = _tiny_function()
    clean = np.array(compiled(f)(X_TEST)).ravel()
    root = _copy_cache(tmp_path / "clean", tmp_path / "ro", monkeypatch)
    _read_only(root, monkeypatch)
    monkeypatch.setattr(compile_module, "_link", lambda *a: pytest.fail("rebuilt"))
    capfd.readouterr()
    np.testing.assert_array_equal(np.array(compiled(f)(X_TEST)).ravel(), clean)
    assert capfd.readouterr().err == ""  # no rebuild, no warning


def test_read_only_cache_with_a_corrupt_library_rebuilds_privately(tmp_path, monkeypatch,
                                                                   capfd):
    f = _tiny_function()
    clean = np.array(compiled(f)(X_TEST)).ravel()
    root = _copy_cache(tmp_path / "clean", tmp_path / "ro", monkeypatch)
    (lib,) = (root / "compiled").glob("qm_heal_tiny_*.so")
    corrupt(lib, "garbage")
    _read_only(root, monkeypatch)
    capfd.readouterr()
    np.testing.assert_array_equal(np.array(compiled(f)(X_TEST)).ravel(), clean)
    err = capfd.readouterr().err
    assert "warning: cache folder" in err and "Read-only file system" in err
    assert cache.usable_root() != root and lib.read_bytes()[:4] != b"\x7fELF"  # left alone


def test_no_usable_folder_at_all_runs_uncompiled(tmp_path, monkeypatch, capfd):
    f = _tiny_function()
    monkeypatch.setenv("QM_PIN_CACHE_DIR", str(_unusable("a-file", tmp_path)))
    real_mkdtemp = tempfile.mkdtemp

    def no_private_folder(*args, **kw):
        if kw.get("prefix") == "qm-pin-cache-":
            raise FileNotFoundError(2, "No such file or directory")
        return real_mkdtemp(*args, **kw)

    monkeypatch.setattr(tempfile, "mkdtemp", no_private_folder)
    g = compiled(f, fallback=True)
    assert g is f
    assert "virtual machine" in capfd.readouterr().err
    with pytest.raises(QmPinError, match="no temporary folder can be made"):
        compiled(f, fallback=False)


def test_unusable_cache_folder_in_the_cli_is_a_warning(tmp_path):
    """A whole command (the compiled simulator) over a cache path that is a file."""
    (tmp_path / "cachefile").write_text("x")
    env = {**os.environ, "QM_PIN_CACHE_DIR": str(tmp_path / "cachefile"),
           "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    res = subprocess.run([sys.executable, "-m", "qm_pin.cli", "simulate", "--t-final", "0.2",
                          "--out", str(tmp_path / "out"), "--no-html"],
                         env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    assert [ln for ln in res.stderr.splitlines() if "warning: cache folder" in ln]


def test_simulate_after_its_library_is_truncated_gives_the_clean_result(tmp_path):
    """The whole command: a clean run, then the cached closed loop cut in half, then a run
    that must rebuild it and write the same arrays."""
    env = {**os.environ, "QM_PIN_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}

    def run(out: str) -> dict[str, np.ndarray]:
        res = subprocess.run([sys.executable, "-m", "qm_pin.cli", "simulate", "--t-final",
                              "0.2", "--out", str(tmp_path / out), "--no-html",
                              "--no-progress"], env=env, capture_output=True, text=True,
                             timeout=300)
        assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
        with np.load(tmp_path / out / "results.npz") as data:
            return {k: data[k] for k in data.files}

    clean = run("clean")
    (lib,) = (tmp_path / "cache" / "compiled").glob("qm_closed_loop_*.so")
    corrupt(lib, "truncate")
    healed = run("healed")
    assert set(healed) == set(clean) and len(clean["t"]) > 100
    for key in clean:
        np.testing.assert_array_equal(healed[key], clean[key], err_msg=key)


# ------------------------------------------------------------ the generator (stand-in)
@pytest.fixture
def fake_toolchain(tmp_path, monkeypatch):
    """A 'compiler' that writes a small executable and counts its builds."""
    from qm_pin.model.pincasadi import build

    count = tmp_path / "builds"
    cxx = tmp_path / "fake-g++"
    cxx.write_text(textwrap.dedent(f"""\
        #!/bin/sh
        out=""
        while [ $# -gt 0 ]; do [ "$1" = -o ] && out="$2"; shift; done
        [ -z "$out" ] && {{ echo "fake-g++ 1.0"; exit 0; }}
        printf '#!/bin/sh\\necho "usage: $0 URDF ROOT OUT_DIR" >&2\\nexit 2\\n' > "$out"
        chmod +x "$out"
        echo x >> {count}
        """))
    cxx.chmod(0o755)
    tc = build.Toolchain(str(cxx), tmp_path, tmp_path, (tmp_path,), ())
    monkeypatch.setattr(build, "toolchain", lambda: tc)
    monkeypatch.setattr(build, "_FAILED", {})
    return build, count


@pytest.mark.parametrize("how", CORRUPTIONS)
def test_corrupt_generator_executable_is_rebuilt(how, fake_toolchain):
    build, count = fake_toolchain
    exe = build.generator(verbose=False)
    assert build.generator(verbose=False) == exe and count.read_text().count("x") == 1
    reference = subprocess.run([str(exe)], capture_output=True, text=True).stderr
    assert reference.startswith("usage: ")
    corrupt(exe, how)
    assert build.generator(verbose=False) == exe
    # rebuilt once; a sound executable that only lost its stamp is stamped again instead
    assert count.read_text().count("x") == (1 if how == "no-stamp" else 2)
    assert subprocess.run([str(exe)], capture_output=True, text=True).stderr == reference


def test_unstamped_generator_that_does_not_run_is_rebuilt(fake_toolchain):
    build, count = fake_toolchain
    exe = build.generator(verbose=False)
    corrupt(exe, "no-stamp")
    corrupt(exe, "truncate")
    assert build.generator(verbose=False) == exe and count.read_text().count("x") == 2
    assert cache.check(exe, json.loads(cache.stamp_path(exe).read_text())["versions"]) is None


# ------------------------------------------------------------ real serialised Functions
@pytest.fixture(scope="module")
def real_generator():
    """The real generator executable of the cache, built now if it is not there (minutes,
    once; tests/test_pincasadi.py uses the same one).  Skipped only where it cannot be built
    (no C++ compiler or headers), and then a failure under QM_PIN_REQUIRE_PINCASADI=1."""
    from qm_pin.model.pincasadi import build

    try:
        tc = build.toolchain()
    except build.PinCasadiUnavailable as exc:
        if os.environ.get("QM_PIN_REQUIRE_PINCASADI") == "1":
            pytest.fail(f"QM_PIN_REQUIRE_PINCASADI=1 but {exc}")
        pytest.skip(str(exc))
    name = f"generator-{build.generator_key(tc, build._opt_level())}"
    return build, tc, name, build.generator()


def test_corrupt_serialised_functions_are_regenerated(real_generator, tmp_path, monkeypatch,
                                                      capfd):
    from qm_pin.model import pincasadi
    from qm_pin.model.params import TABLE_II
    from qm_pin.model.robot import load_robot

    build, tc, name, found = real_generator
    root = tmp_path / "clean"
    (root / name).mkdir(parents=True)
    exe = root / name / build.EXECUTABLE
    shutil.copy2(found, exe)  # a copy, stamped as a build here would stamp it
    cache.write_stamp(exe, build.generator_versions(tc, build._opt_level()))
    monkeypatch.setattr(build, "_compile", lambda *a: pytest.fail("generator rebuilt"))
    xml = load_robot(TABLE_II).urdf_xml
    rng = np.random.default_rng(3)
    q = np.r_[rng.normal(size=3), [0.1, -0.2, 0.05, 0.97], rng.normal(size=2)]
    q[3:7] /= np.linalg.norm(q[3:7])
    v, tau = rng.normal(size=8), rng.normal(size=8)

    def values(f: pincasadi.PinFunctions) -> list[np.ndarray]:
        return [np.array(f.aba(q, v, tau)).ravel(), np.array(f.crba(q)).ravel(),
                np.array(f.frames["ee"](q)[0]).ravel()]

    clean = values(pincasadi.pinocchio_functions(xml, "free-flyer", ("ee",)))
    (folder,) = [p for p in (root / "functions").iterdir() if p.is_dir()]
    cases = [(how, target) for target in ("aba.casadi", "frame_0.casadi")
             for how in ("truncate", "garbage", "delete")]
    cases += [("manifest-version", "manifest.json"), ("manifest-delete", "manifest.json"),
              ("manifest-garbage", "manifest.json")]
    for how, target in cases:
        case_root = tmp_path / f"{how}-{target}"
        shutil.copytree(root, case_root, symlinks=True)
        monkeypatch.setenv("QM_PIN_CACHE_DIR", str(case_root))
        path = case_root / "functions" / folder.name / target
        if how == "manifest-version":
            manifest = json.loads(path.read_text())
            manifest["versions"]["casadi"] = "0.0.1"
            path.write_text(json.dumps(manifest))
        elif how == "manifest-delete":
            path.unlink()
        elif how == "manifest-garbage":
            path.write_bytes(b"\x00\xff" * 40)
        else:
            corrupt(path, how)
        capfd.readouterr()
        healed = values(pincasadi.pinocchio_functions(xml, "free-flyer", ("ee",)))
        for a, b in zip(healed, clean):
            np.testing.assert_array_equal(a, b)
        assert pincasadi.folder_problem(path.parent, pincasadi.functions_versions(exe)) is None
        assert "regenerating" in capfd.readouterr().err or how == "manifest-delete"


_GENERATE_AND_PRINT = textwrap.dedent("""
    import json, sys, numpy as np, pinocchio as pin
    from qm_pin.model import pincasadi
    from qm_pin.model.params import TABLE_II
    from qm_pin.model.robot import load_robot
    f = pincasadi.pinocchio_functions(load_robot(TABLE_II).urdf_xml, "free-flyer", ("ee",))
    q = pin.neutral(f.model)
    print(json.dumps(np.array(f.aba(q, np.full(8, 0.3), np.full(8, 0.1))).ravel().tolist()))
""")


def test_two_processes_generating_the_same_functions_at_once_agree(real_generator, tmp_path):
    build, tc, name, found = real_generator
    root = tmp_path / "shared"
    (root / name).mkdir(parents=True)
    exe = root / name / build.EXECUTABLE
    shutil.copy2(found, exe)
    cache.write_stamp(exe, build.generator_versions(tc, build._opt_level()))
    env = {**os.environ, "QM_PIN_CACHE_DIR": str(root),
           "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    procs = [subprocess.Popen([sys.executable, "-c", _GENERATE_AND_PRINT], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1] for o in outs]
    assert json.loads(outs[0][0]) == json.loads(outs[1][0])
    from qm_pin.model import pincasadi

    (folder,) = [p for p in (root / "functions").iterdir() if p.is_dir()]
    assert pincasadi.folder_problem(folder, pincasadi.functions_versions(exe)) is None
    assert not [p for p in (root / "functions").iterdir() if p.name.startswith(cache.TEMP_MARK)]
