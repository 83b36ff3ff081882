"""Compile CasADi Functions to native code with the system C compiler, cached on disk.

``compiled(f)`` generates C for ``f`` (``Function.generate``), builds a shared library with
``gcc -O2 -shared -fPIC`` and loads it with ``casadi.external``.  Libraries are cached under
``$QM_PIN_CACHE`` (default ``~/.cache/qm-pin``), keyed by a SHA-256 of the serialised
function, the flags and the CasADi version, so a function is built once per machine.
Without a C compiler (or if the build fails) the function runs on CasADi's virtual machine
and a one-line note says so.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

DEFAULT_FLAGS = ("-O2",)


def cache_dir() -> Path:
    """Folder of the compiled libraries (created on demand)."""
    root = os.environ.get("QM_PIN_CACHE") or Path.home() / ".cache" / "qm-pin"
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


def function_key(f: ca.Function, flags: tuple[str, ...]) -> str:
    """Hash of a function's serialisation, the compiler flags and the CasADi version."""
    h = hashlib.sha256(f.serialize().encode())
    h.update(" ".join(flags).encode())
    h.update(ca.__version__.encode())
    return h.hexdigest()[:20]


def compiler() -> str | None:
    """The C compiler to use ($CC, else gcc, else cc), or None."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return name
    return None


def _build(f: ca.Function, lib: Path, cc: str, flags: tuple[str, ...]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        c_file = f"{f.name()}.c"
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            f.generate(c_file, {"with_header": False})
        finally:
            os.chdir(cwd)
        partial = lib.with_suffix(f".{os.getpid()}.tmp")
        subprocess.run([cc, *flags, "-shared", "-fPIC", "-o", str(partial),
                        str(Path(tmp) / c_file), "-lm"], check=True, capture_output=True)
        os.replace(partial, lib)


def compiled(f: ca.Function, flags: tuple[str, ...] = DEFAULT_FLAGS,
             quiet: bool = False) -> ca.Function:
    """Native version of ``f`` (same inputs and outputs), or ``f`` itself as a fallback."""
    cc = compiler()
    if cc is None:
        if not quiet:
            print("qm-pin: note: no C compiler found, running the CasADi virtual machine "
                  "(slower)", file=sys.stderr)
        return f
    lib = cache_dir() / f"{f.name()}_{function_key(f, flags)}.so"
    if not lib.exists():
        try:
            _build(f, lib, cc, flags)
        except (subprocess.CalledProcessError, OSError) as exc:
            if not quiet:
                print(f"qm-pin: note: compiling {f.name()} failed ({exc}); running the CasADi "
                      "virtual machine (slower)", file=sys.stderr)
            return f
    return ca.external(f.name(), str(lib))
