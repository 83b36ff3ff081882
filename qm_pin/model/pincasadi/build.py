"""Build (once) and cache the C++ generator of :mod:`qm_pin.model.pincasadi`, from pip wheels only.

What the build uses, all found in the Python environment:

* the system C++ compiler (``$CXX``, else ``g++``, ``c++`` or ``clang++`` on ``PATH``);
* Pinocchio's templated headers and ``libpinocchio_parsers`` (the ``libpinocchio`` wheel),
  Boost (``cmeel-boost``), urdfdom's ``urdf_model/model.h`` (``cmeel-urdfdom-headers``),
  all under ``site-packages/cmeel.prefix``;
* CasADi's headers, ``libcasadi`` and Eigen 3.4 (``casadi/include/eigen3``) from the casadi
  wheel.

The compile definitions are read from ``cmeel.prefix/lib/cmake/pinocchio/pinocchioTargets.cmake``
(``INTERFACE_COMPILE_DEFINITIONS`` of ``pinocchio_headers`` and ``pinocchio_parsers``).  No
``-march=native`` (it breaks Eigen's alignment across Pinocchio's pre-built libraries).

The executable is cached under :func:`~qm_pin.infra.cache.usable_root` in a folder keyed by the
versions of pin and casadi, the compiler, the flags and the generator source, so it is built
once per machine and environment.  A build takes a few minutes and several GB of memory (see
benchmarks/README.md); it runs under ``nice`` and an exclusive file lock (one build at a
time).  The executable is used only if it matches its stamp (size, SHA-256, versions:
:func:`qm_pin.infra.cache.check`); a truncated, altered or other-version executable is rebuilt; one
without a stamp (built before stamps existed) is stamped if it runs and answers with the
generator's usage line, else rebuilt.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from ...infra import cache
from ...infra.atomic import write_text
from ...infra.errors import QmPinError
from ...infra.interrupt import run_child

GENERATOR_SOURCE = Path(__file__).with_name("generator.cpp")
EXECUTABLE = "qm_pin_pincasadi_gen"
#: Optimisation level of the generator (it runs once per URDF, in well under a second, so
#: a cheap build matters more than a fast executable).  Override with QM_PIN_PINCASADI_OPT.
DEFAULT_OPT = "-O1"
#: What a build of the generator takes, as measured with ``nice python
#: benchmarks/bench_pincasadi.py --rebuild`` (benchmarks/README.md: 249 s wall, 4.6 GB peak
#: on a shared 2-core Xeon; the bare compiler run 3:17 and 4.7 GB under /usr/bin/time -v).
#: The estimate printed before a build is the last build recorded in the cache when one was
#: recorded (``build_seconds.txt`` beside an executable), else this.
TYPICAL_BUILD_S, BUILD_PEAK_GB = 249.0, 4.7
#: Seconds between two progress lines while the compiler runs.
PROGRESS_EVERY = 20.0
#: Definitions of pinocchioTargets.cmake that the generator must not take (no collision
#: support is compiled in; generator expressions are CMake-only).
_SKIPPED_DEFINITIONS = ("PINOCCHIO_WITH_COLLISION", "PINOCCHIO_WITH_HPP_FCL")


class PinCasadiUnavailable(QmPinError):
    """The generator cannot be built here: a compiler, header or library is missing."""


class PinCasadiBuildError(QmPinError):
    """The compiler or the generator failed."""


@dataclass(frozen=True)
class Toolchain:
    """Everything the build needs, located in this environment."""

    compiler: str
    cmeel_prefix: Path
    casadi_dir: Path
    include_dirs: tuple[Path, ...]
    definitions: tuple[str, ...]

    def flags(self, opt: str) -> list[str]:
        """Compiler and linker arguments (without source and output)."""
        lib = self.cmeel_prefix / "lib"
        return ["-std=c++17", opt, "-w",
                *(f"-D{d}" for d in self.definitions),
                *(f"-I{p}" for p in self.include_dirs),
                f"-L{self.casadi_dir}", "-lcasadi", f"-L{lib}",
                "-lpinocchio_parsers", "-lpinocchio_default",
                f"-Wl,-rpath,{self.casadi_dir}", f"-Wl,-rpath,{lib}"]




def find_compiler() -> str | None:
    """The C++ compiler to use, or None."""
    for name in (os.environ.get("CXX"), "g++", "c++", "clang++"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def find_cmeel_prefix() -> Path | None:
    """``site-packages/cmeel.prefix`` holding Pinocchio's headers, or None."""
    candidates = []
    try:
        import pinocchio

        candidates.append(Path(pinocchio.__file__).resolve().parents[4])
    except ImportError:
        pass
    candidates += [Path(p) / "cmeel.prefix" for p in sys.path if p]
    for c in candidates:
        if (c / "include" / "pinocchio").is_dir():
            return c
    return None


def find_casadi_dir() -> Path | None:
    """The casadi wheel's folder (libcasadi and include/), or None."""
    try:
        import casadi
    except ImportError:
        return None
    d = Path(casadi.__file__).resolve().parent
    return d if (d / "include" / "casadi" / "casadi.hpp").is_file() else None


def _include_dirs(prefix: Path, casadi_dir: Path) -> tuple[Path, ...]:
    inc = prefix / "include"
    dirs = [inc, inc / "urdfdom_headers", casadi_dir / "include",
            casadi_dir / "include" / "eigen3", inc / "eigen3"]
    return tuple(d for d in dirs if d.is_dir())


#: (file looked for, where it comes from) -- checked in the include folders.
_REQUIRED_HEADERS = (
    ("pinocchio/autodiff/casadi.hpp", "pip install libpinocchio (comes with pin)"),
    ("urdf_model/model.h", "pip install cmeel-urdfdom-headers"),
    ("boost/version.hpp", "pip install cmeel-boost (comes with pin)"),
    ("casadi/casadi.hpp", "pip install casadi"),
    ("Eigen/Core", "pip install casadi (ships Eigen under casadi/include/eigen3)"),
)


def _missing(prefix: Path, casadi_dir: Path, dirs: tuple[Path, ...]) -> list[str]:
    """What is missing, one entry per item, each with the fix."""
    out = [f"header {h} ({fix})" for h, fix in _REQUIRED_HEADERS
           if not any((d / h).is_file() for d in dirs)]
    libs = [(casadi_dir, "libcasadi.so"), (prefix / "lib", "libpinocchio_parsers.so"),
            (prefix / "lib", "libpinocchio_default.so")]
    out += [f"library {d / n}" for d, n in libs if not (d / n).exists()]
    if not _targets_file(prefix).is_file():
        out.append(f"file {_targets_file(prefix)} (pip install libpinocchio)")
    return out


def _targets_file(prefix: Path) -> Path:
    return prefix / "lib" / "cmake" / "pinocchio" / "pinocchioTargets.cmake"


def compile_definitions(prefix: Path) -> tuple[str, ...]:
    """INTERFACE_COMPILE_DEFINITIONS of pinocchio_headers and pinocchio_parsers."""
    text = _targets_file(prefix).read_text(encoding="utf-8")
    defs: list[str] = []
    for target in ("pinocchio_headers", "pinocchio_parsers"):
        block = re.search(rf"set_target_properties\(pinocchio::{target} PROPERTIES(.*?)\n\)",
                          text, re.S)
        m = block and re.search(r'INTERFACE_COMPILE_DEFINITIONS "([^"]*)"', block.group(1))
        for d in (m.group(1).split(";") if m else []):
            if d and "$<" not in d and d not in _SKIPPED_DEFINITIONS and d not in defs:
                defs.append(d)
    return tuple(defs)


def toolchain() -> Toolchain:
    """Locate compiler, headers and libraries; :class:`PinCasadiUnavailable` names what is not."""
    compiler, prefix, casadi_dir = find_compiler(), find_cmeel_prefix(), find_casadi_dir()
    missing = [] if compiler else ["a C++ compiler (g++: apt-get install g++, or set CXX)"]
    if prefix is None:
        missing.append("Pinocchio's headers (site-packages/cmeel.prefix/include/pinocchio: "
                       "pip install pin)")
    if casadi_dir is None:
        missing.append("CasADi's headers (casadi/include/casadi/casadi.hpp: pip install casadi)")
    if prefix is not None and casadi_dir is not None:
        missing += _missing(prefix, casadi_dir, _include_dirs(prefix, casadi_dir))
    if missing:
        raise PinCasadiUnavailable("cannot build the Pinocchio-CasADi generator: missing "
                                   + "; ".join(missing))
    assert compiler and prefix and casadi_dir
    return Toolchain(compiler, prefix, casadi_dir, _include_dirs(prefix, casadi_dir),
                     compile_definitions(prefix))


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "none"


@lru_cache(maxsize=8)
def _compiler_version(compiler: str) -> str:
    out = subprocess.run([compiler, "--version"], capture_output=True, text=True, check=False)
    return out.stdout.splitlines()[0] if out.stdout else compiler


def generator_key(tc: Toolchain, opt: str) -> str:
    """Cache key: pin, libpinocchio and casadi versions, compiler, flags, generator source."""
    h = hashlib.sha256()
    for part in (_version("pin"), _version("libpinocchio"), _version("casadi"),
                 _compiler_version(tc.compiler), " ".join(tc.flags(opt))):
        h.update(part.encode() + b"\0")
    h.update(GENERATOR_SOURCE.read_bytes())
    return h.hexdigest()[:16]


def _opt_level() -> str:
    opt = os.environ.get("QM_PIN_PINCASADI_OPT", DEFAULT_OPT)
    if not re.fullmatch(r"-O[0-3sg]", opt):
        raise QmPinError(f"QM_PIN_PINCASADI_OPT must be -O0..-O3, -Os or -Og, got '{opt}'")
    return opt


#: Builds that failed in this process (folder -> message): not retried (minutes each).
_FAILED: dict[Path, str] = {}


def generator_versions(tc: Toolchain, opt: str) -> dict[str, str]:
    """Version stamp of the generator executable (:func:`qm_pin.infra.cache.version_stamp`)."""
    return cache.version_stamp(libpinocchio=_version("libpinocchio"),
                               compiler=_compiler_version(tc.compiler),
                               flags=" ".join(tc.flags(opt)), key=generator_key(tc, opt))


def generator(verbose: bool = True) -> Path:
    """Path of the generator executable, building it first if it is not cached (or unusable)."""
    tc = toolchain()
    opt = _opt_level()
    versions = generator_versions(tc, opt)
    found = cache.existing(f"generator-{generator_key(tc, opt)}", EXECUTABLE)
    if cache.check(found, versions) is None:  # usable even in a read-only cache folder
        return found
    folder = cache.subfolder(f"generator-{generator_key(tc, opt)}")
    exe = folder / EXECUTABLE
    if cache.check(exe, versions) is None:
        return exe
    if folder in _FAILED:
        raise PinCasadiBuildError(_FAILED[folder])
    with cache.build_lock(exe):  # another process may be building it right now
        why = cache.check(exe, versions)
        if why == "no stamp" and _answers_like_the_generator(exe):
            cache.write_stamp(exe, versions)  # built before stamps existed: adopted
            why = None
        if why is not None:
            if why != "missing":
                cache.note(f"cached Pinocchio-CasADi generator {exe} is unusable ({why}); "
                           "rebuilding it")
            cache.discard(exe)
            try:
                _compile(tc, opt, exe, verbose)
            except PinCasadiBuildError as exc:
                _FAILED[folder] = str(exc)
                raise
            cache.write_stamp(exe, versions)
    return exe


def _answers_like_the_generator(exe: Path) -> bool:
    """True if ``exe`` runs and prints the generator's usage line (exit 2, no arguments).

    Lets an executable built before stamps existed (its folder name already holds every
    version it depends on) be stamped instead of rebuilt for minutes.
    """
    try:
        res = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return False
    return res.returncode == 2 and res.stderr.startswith("usage: ") and "OUT_DIR" in res.stderr


def estimated_build_seconds() -> float:
    """The last build time of the generator recorded in the cache (any version), else
    :data:`TYPICAL_BUILD_S`."""
    times = []
    for record in cache.cache_root().glob("generator-*/build_seconds.txt"):
        with contextlib.suppress(OSError, ValueError):
            times.append((record.stat().st_mtime, float(record.read_text().strip())))
    good = [t for _, t in sorted(times) if t > 0]
    return good[-1] if good else TYPICAL_BUILD_S


def duration_text(seconds: float) -> str:
    """'45 s', '3 min 20 s'."""
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    minutes, rest = divmod(seconds, 60)
    return f"{minutes} min {rest} s" if rest else f"{minutes} min"


@contextlib.contextmanager
def elapsed_reporter(what: str, estimate_s: float | None, every: float | None = None,
                     stream=None):
    """While the block runs, a line on stderr every ``every`` seconds (default
    :data:`PROGRESS_EVERY`): ``qm-pin: <what>: 1 min 20 s elapsed (about 4 min in all)``."""
    every = PROGRESS_EVERY if every is None else every
    stop = threading.Event()
    t0 = time.monotonic()

    def report() -> None:
        while not stop.wait(every):
            elapsed = time.monotonic() - t0
            if estimate_s is None:
                tail = ""
            elif elapsed <= estimate_s:
                tail = f" (about {duration_text(estimate_s)} in all)"
            else:
                tail = (f" (longer than the {duration_text(estimate_s)} expected: the machine "
                        "is busy or short of memory)")
            print(f"qm-pin: {what}: {duration_text(elapsed)} elapsed{tail}",
                  file=stream or sys.stderr, flush=True)

    thread = threading.Thread(target=report, name="qm-pin progress", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def _compile(tc: Toolchain, opt: str, exe: Path, verbose: bool) -> None:
    """Compile generator.cpp to ``exe`` (atomically: a temporary file renamed at the end)."""
    tmp = cache.temp_path(exe)
    cmd = [tc.compiler, str(GENERATOR_SOURCE), "-o", str(tmp), *tc.flags(opt)]
    if shutil.which("nice"):
        cmd = ["nice", "-n", "10", *cmd]
    estimate = estimated_build_seconds()
    if verbose:
        print(f"qm-pin: building the Pinocchio-CasADi generator once ({opt}) into "
              f"{exe.parent}: about {duration_text(estimate)} and {BUILD_PEAK_GB:g} GB of "
              "memory; later runs reuse it", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    progress = elapsed_reporter("building the Pinocchio-CasADi generator", estimate) \
        if verbose else contextlib.nullcontext()
    try:  # the compiler dies with us on a signal; no partial executable is left
        with progress:
            res = run_child(cmd)
        log = exe.with_name("build.log")
        write_text(log, " ".join(cmd) + "\n\n" + res.stdout + res.stderr)
        if res.returncode != 0:
            first = next((ln for ln in res.stderr.splitlines() if "error" in ln),
                         res.stderr.strip()[-300:] or f"exit status {res.returncode}")
            raise PinCasadiBuildError(f"building the Pinocchio-CasADi generator failed: "
                                      f"{first} (full log: {log})")
        os.replace(tmp, exe)
    finally:
        tmp.unlink(missing_ok=True)
    write_text(exe.parent / "build_seconds.txt", f"{time.perf_counter() - t0:.1f}\n")
    if verbose:
        print(f"qm-pin: generator built in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
