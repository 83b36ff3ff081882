"""Compile CasADi Functions (and small C sources) to shared libraries, cached on disk.

The one place where qm-pin calls the C compiler for generated code (the simulator's closed
loop, the optimiser's stage functions and Riccati pass; the C++ generator of
:mod:`qm_pin.pincasadi` shares the cache folder).  Libraries live under :func:`cache_root`
(``$QM_PIN_CACHE_DIR``, else ``$XDG_CACHE_HOME/qm-pin``, else ``~/.cache/qm-pin``), named
by a SHA-256 of the serialised Function (or source), the flags, the CPU and the CasADi
version, so each is built once per machine and a later process only loads it.  Builds write
to a temporary name and rename it, so concurrent processes never load a partial file.

Never compile with ``-ffast-math`` here: a shared library linked with it switches the whole
process to flush-to-zero when it is loaded.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import sys
import tempfile
from pathlib import Path

import casadi as ca

from .errors import QmPinError
from .interrupt import run_child

#: Bump to invalidate every cached library when the generated code changes meaning.
CACHE_VERSION = "2"


def cache_root() -> Path:
    """``$QM_PIN_CACHE_DIR``, else ``$XDG_CACHE_HOME/qm-pin``, else ``~/.cache/qm-pin``."""
    if os.environ.get("QM_PIN_CACHE_DIR"):
        return Path(os.environ["QM_PIN_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "qm-pin"


def cache_dir() -> Path:
    """Folder of the compiled libraries (created on demand)."""
    path = cache_root() / "compiled"
    path.mkdir(parents=True, exist_ok=True)
    return path


def machine_key() -> str:
    """CPU, platform and CasADi version: part of every cache key (-march=native code)."""
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.machine()}|{cpu}|{ca.__version__}|{CACHE_VERSION}"


def compiler() -> str | None:
    """The C compiler to use (``$CC``, gcc or cc), or None if there is none."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return name
    return None


def _link(cc: str, flags: tuple[str, ...], source: Path, lib: Path) -> None:
    partial = lib.with_suffix(f".{os.getpid()}.tmp")
    cmd = [cc, *flags, "-fPIC", "-shared", str(source), "-o", str(partial), "-lm"]
    try:  # the compiler dies with us on a signal (qm_pin.interrupt.run_child)
        res = run_child(cmd)
        if res.returncode != 0:
            raise QmPinError(f"compiling {source.name} failed: {res.stderr.strip()[:200]}")
        os.replace(partial, lib)
    finally:
        partial.unlink(missing_ok=True)


def compiled(f: ca.Function, key: str = "", flags: tuple[str, ...] = ("-O2",),
             fallback: bool = False, quiet: bool = False) -> ca.Function:
    """``f`` as a compiled ``casadi.external`` Function with the same inputs and outputs.

    Without a C compiler, or if the build fails, ``fallback=True`` returns ``f`` itself
    (CasADi's virtual machine, slower; a one-line note unless ``quiet``), and
    ``fallback=False`` raises :class:`QmPinError`.
    """
    cc = compiler()
    if cc is None:
        return _fallback(f, "no C compiler found", fallback, quiet)
    content = f"{key}|{flags}|{machine_key()}|".encode() + f.serialize().encode()
    lib = cache_dir() / f"{f.name()}_{hashlib.sha256(content).hexdigest()[:20]}.so"
    if not lib.exists():
        try:
            with tempfile.TemporaryDirectory() as tmp:
                source = Path(tmp) / f"{f.name()}.c"
                generator = ca.CodeGenerator(source.name, {"with_header": False})
                generator.add(f)
                generator.generate(tmp + os.sep)
                _link(cc, flags, source, lib)
        except (QmPinError, OSError) as exc:
            return _fallback(f, str(exc), fallback, quiet)
    return ca.external(f.name(), str(lib))


def _fallback(f: ca.Function, why: str, fallback: bool, quiet: bool) -> ca.Function:
    if not fallback:
        raise QmPinError(f"cannot compile {f.name()}: {why}")
    if not quiet:
        print(f"qm-pin: note: {why}; running {f.name()} on CasADi's virtual machine (slower)",
              file=sys.stderr)
    return f


def compiled_c_library(source: Path, flags: tuple[str, ...] = ("-O3",)):
    """``ctypes.CDLL`` of a C source file, built once and cached by its content."""
    import ctypes

    cc = compiler()
    if cc is None:
        raise QmPinError(f"no C compiler (gcc or cc) found to build {Path(source).name}")
    text = Path(source).read_bytes()
    digest = hashlib.sha256(text + f"{flags}|{machine_key()}".encode()).hexdigest()[:20]
    lib = cache_dir() / f"{Path(source).stem}_{digest}.so"
    if not lib.exists():
        _link(cc, flags, Path(source), lib)
    return ctypes.CDLL(str(lib))
