"""Compile CasADi Functions to shared libraries once, cached on disk by a content hash.

``compiled(f, key)`` generates C code for ``f``, builds it with ``gcc -O2 -shared`` into
``$QM_PIN_CACHE`` (default ``~/.cache/qm-pin/ocp``) under a name derived from ``key``, the
serialised Function, the flags and the CPU, and returns ``casadi.external`` of it.  A
later call (in the same or another process) with the same key loads the library without
compiling.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from qm_pin.errors import QmPinError

#: Bump to invalidate every cached library when the generated code changes meaning.
CACHE_VERSION = "1"


def cache_dir() -> Path:
    root = os.environ.get("QM_PIN_CACHE") or Path.home() / ".cache" / "qm-pin" / "ocp"
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


def _machine() -> str:
    """CPU and platform, part of every cache key (libraries may use -march=native)."""
    import platform

    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.machine()}|{cpu}|{ca.__version__}"


def compiler() -> str | None:
    """The C compiler to use (``$CC``, gcc or cc), or None if there is none."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return name
    return None


def compiled(f: ca.Function, key: str, flags: tuple[str, ...] = ("-O2",)) -> ca.Function:
    """``f`` as a compiled external Function (interpreted ``f`` if no C compiler exists)."""
    cc = compiler()
    if cc is None:
        return f
    content = f"{CACHE_VERSION}|{key}|{flags}|{_machine()}|".encode() + f.serialize().encode()
    digest = hashlib.sha256(content).hexdigest()[:16]
    lib = cache_dir() / f"{f.name()}_{digest}.so"
    if not lib.exists():
        _build(f, lib, cc, flags)
    return ca.external(f.name(), str(lib))


def _build(f: ca.Function, lib: Path, cc: str, flags: tuple[str, ...]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / f"{f.name()}.c"
        cg = ca.CodeGenerator(src.name, {"with_header": False})
        cg.add(f)
        cg.generate(tmp + os.sep)
        tmp_lib = lib.with_suffix(f".{os.getpid()}.tmp")
        cmd = [cc, *flags, "-fPIC", "-shared", str(src), "-o", str(tmp_lib), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise QmPinError(f"compiling {f.name()} failed: {res.stderr.strip()[:200]}")
        os.replace(tmp_lib, lib)   # atomic: concurrent processes never load a partial file


def compiled_c_library(source: Path, flags: tuple[str, ...] = ("-O3",)):
    """ctypes.CDLL of a C source file of this package, built once and cached by content."""
    import ctypes

    cc = compiler()
    if cc is None:
        raise QmPinError("no C compiler (gcc or cc) found: the gn solver needs one; "
                         "use --solver ipopt or fatrop")
    text = Path(source).read_bytes()
    digest = hashlib.sha256(text + f"{flags}|{_machine()}".encode()).hexdigest()[:16]
    lib = cache_dir() / f"{Path(source).stem}_{digest}.so"
    if not lib.exists():
        tmp_lib = lib.with_suffix(f".{os.getpid()}.tmp")
        cmd = [cc, *flags, "-fPIC", "-shared", str(source), "-o", str(tmp_lib), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise QmPinError(f"compiling {source} failed: {res.stderr.strip()[:200]}")
        os.replace(tmp_lib, lib)
    return ctypes.CDLL(str(lib))
