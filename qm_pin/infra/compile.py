"""Compile CasADi Functions (and small C sources) to shared libraries, cached on disk.

The one place where qm-pin calls the C compiler for generated code (the simulator's closed
loop, the optimiser's stage functions and Riccati pass; the C++ generator of
:mod:`qm_pin.model.pincasadi` shares the cache folder).  Libraries live under
:func:`~qm_pin.infra.cache.usable_root` ``/compiled``, named by a SHA-256 of the serialised Function
(or source), the flags, the CPU and the CasADi version, so each is built once per machine
and a later process only loads it.

Each library is trusted only after :func:`qm_pin.infra.cache.check` (size, SHA-256 and versions of
its stamp) and loaded in a guarded way: a corrupt, missing or stale library is rebuilt, a
library that still does not load is rebuilt once more, and after that the Function runs on
CasADi's virtual machine (``fallback=True``) or a :class:`QmPinError` is raised.  Builds
write to a temporary name and rename it under a lock, so concurrent processes never load a
partial file (see ``docs/reliability.md``).

Without any C compiler (:func:`compiler` is None) nothing is built: :func:`compiled` returns
the Function itself (CasADi's virtual machine) whatever ``fallback`` says, and the project's
own C sources have exact numpy counterparts chosen by their callers
(``ocp/riccati_numpy.py``, ``ocp/csolver/kernels_numpy.py``, the metrics of
:mod:`qm_pin.sim.metrics_c`); :func:`note_no_compiler` says so once per process
(``docs/requirements.md``).

Never compile with ``-ffast-math`` here: a shared library linked with it switches the whole
process to flush-to-zero when it is loaded.

:class:`Background` serves a Function at once: its library when the cache holds it, else
CasADi's virtual machine while a detached process (:func:`_build_worker`) builds the library
for the next call or the next run.  With :data:`EXACT_FLAGS` the library computes what the
virtual machine computes, bit for bit, so where a Function runs never changes a result.
A library's name needs the Function, whose graph may take seconds to build; :func:`indexed`
finds it without the graph, under a key of what the graph is made from (the caller's
structure key and :func:`code_stamp`, the source of the code that builds it), recorded by
:func:`record_index` when the graph was first built.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

import casadi as ca

from . import cache, interrupt
from .cache import cache_root  # noqa: F401  (public: the cache folder of the project)
from .errors import QmPinError
from .interrupt import run_child

#: Bump to invalidate every cached library when the generated code changes meaning.
CACHE_VERSION = "2"
#: The folder of the qm_pin package (its sources are part of the callers' index keys).
PACKAGE_DIR = str(Path(__file__).resolve().parents[1])
#: gcc flags whose code gives CasADi's virtual machine's results bit for bit: no fused
#: multiply-add (``-ffp-contract=off``: -march=native alone contracts a * b + c at -O2) and
#: no vectoriser (-O2's SLP pass reorders some sums: 6e-17 differences measured), so a
#: Function gives the same iterates compiled or not (tests/test_compile_background.py).
#: Against -O2/-O3 -march=native: gcc is faster, evaluation a little slower (measured in
#: benchmarks/README.md, "Cold start").
EXACT_FLAGS = ("-O1", "-march=native", "-ffp-contract=off")


def cache_dir() -> Path:
    """Folder of the compiled libraries (created on demand; a private one if unusable)."""
    return cache.subfolder("compiled")


@lru_cache(maxsize=1)
def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else ``platform.processor()``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


@lru_cache(maxsize=1)
def machine_key() -> str:
    """CPU, platform and CasADi version: part of every cache key (-march=native code)."""
    return f"{platform.machine()}|{cpu_model()}|{ca.__version__}|{CACHE_VERSION}"


def compiler() -> str | None:
    """The C compiler to use (``$CC``, gcc or cc), or None if there is none."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return name
    return None


#: The one line printed (once per process) when the uncompiled counterparts run.
NO_COMPILER_NOTE = ("no C compiler (gcc or cc) on PATH: the simulator, optimiser and MPC run "
                    "uncompiled (numpy, CasADi's virtual machine): same results, slower; "
                    "install gcc to make them fast (docs/requirements.md)")
_noted = False


def note_no_compiler() -> None:
    """Print :data:`NO_COMPILER_NOTE` on stderr, once per process."""
    global _noted
    if not _noted:
        _noted = True
        print(f"qm-pin: note: {NO_COMPILER_NOTE}", file=sys.stderr)


def _versions(cc: str, flags: tuple[str, ...]) -> dict[str, str]:
    return cache.version_stamp(compiler=cc, flags=" ".join(flags), machine=machine_key())


def _link(cc: str, flags: tuple[str, ...], source: Path, lib: Path) -> None:
    """Compile ``source`` to ``lib`` (temporary name, rename, then the stamp)."""
    partial = cache.temp_path(lib)
    cmd = [cc, *flags, "-fPIC", "-shared", str(source), "-o", str(partial), "-lm"]
    try:  # the compiler dies with us on a signal (qm_pin.infra.interrupt.run_child)
        res = run_child(cmd)
        if res.returncode != 0:
            raise QmPinError(f"compiling {source.name} failed: {res.stderr.strip()[:200]}")
        with open(partial, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(partial, lib)
    finally:
        partial.unlink(missing_ok=True)
    cache.write_stamp(lib, _versions(cc, flags))


def _ensure(lib: Path, cc: str, flags: tuple[str, ...], build, force: bool = False) -> None:
    """Make ``lib`` a library that passes its check: build it (``build()``) if it does not."""
    versions = _versions(cc, flags)
    why = None if force else cache.check(lib, versions)
    if why is None and not force:
        return
    with cache.build_lock(lib):
        why = cache.check(lib, versions)  # another process may have built it meanwhile
        if why is None and not force:
            return
        if force or why not in ("missing",):
            cache.note(f"cached {lib.name} is unusable ({'does not load' if force else why}); "
                       "rebuilding it")
        cache.discard(lib)
        build()
        _failed_marker(lib).unlink(missing_ok=True)   # a background build that failed before


def _library(name: str, cc: str, flags: tuple[str, ...], build, force: bool) -> Path:
    """Path of a library that passes its check: the cached one (even in a read-only cache
    folder), else one built now in :func:`cache_dir` (``force``: always built now)."""
    if not force:
        found = cache.existing("compiled", name)
        if cache.check(found, _versions(cc, flags)) is None:
            return found
    lib = cache_dir() / name
    _ensure(lib, cc, flags, lambda: build(lib), force=force)
    return lib


def named_mapaccum(f: ca.Function, name: str, n: int) -> ca.Function:
    """``f.mapaccum(name, n)``, named ``name`` for every ``n``.

    CasADi returns ``f`` itself (its own name) for ``n = 1``; a caller that looks the
    compiled symbol up by ``name`` (ctypes) would then find none.
    """
    F = f.mapaccum(name, n)
    if F.name() == name:
        return F
    args = F.mx_in()
    return ca.Function(name, args, F.call(args), F.name_in(), F.name_out())


def compiled_library(f: ca.Function, key: str = "", flags: tuple[str, ...] = ("-O2",),
                     force: bool = False) -> Path:
    """Path of the shared library of ``f``, checked against its stamp (built if needed).

    The library exports CasADi's C interface of ``f`` (``f.name()``, ``<name>_work``, ...),
    for ``casadi.external`` or ``ctypes``.  ``force``: rebuild it even if it passes its
    check (a verified library that still does not load).  Raises :class:`QmPinError`
    without a C compiler or a usable cache folder, or if the build fails.
    """
    cc = compiler()
    if cc is None:
        raise QmPinError(f"cannot compile {f.name()}: no C compiler found")
    name = library_name(f, key, flags)
    try:
        return _library(name, cc, flags, lambda lib: _build_function(f, cc, flags, lib),
                        force=force)
    except OSError as exc:
        raise QmPinError(f"cannot compile {f.name()}: {exc}") from None


def library_name(f: ca.Function, key: str = "", flags: tuple[str, ...] = ("-O2",)) -> str:
    """File name of ``f``'s library: a SHA-256 of ``key``, the flags, the machine and the
    serialised Function (remembered for the last Functions asked about)."""
    memo = (id(f), key, tuple(flags))
    hit = _NAMES.get(memo)
    if hit is not None and hit[0] is f:
        return hit[1]
    content = f"{key}|{tuple(flags)}|{machine_key()}|".encode() + f.serialize().encode()
    name = f"{f.name()}_{hashlib.sha256(content).hexdigest()[:20]}.so"
    if len(_NAMES) >= 32:
        _NAMES.pop(next(iter(_NAMES)))
    _NAMES[memo] = (f, name)
    return name


_NAMES: dict[tuple, tuple[ca.Function, str]] = {}


def _build_function(f: ca.Function, cc: str, flags: tuple[str, ...], lib: Path) -> None:
    """CasADi's C code of ``f``, compiled to ``lib`` (:func:`_link`)."""
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp) / f"{f.name()}.c"
        generator = ca.CodeGenerator(source.name, {"with_header": False})
        generator.add(f)
        generator.generate(tmp + os.sep)
        _link(cc, flags, source, lib)


def compiled(f: ca.Function, key: str = "", flags: tuple[str, ...] = ("-O2",),
             fallback: bool = False, quiet: bool = False) -> ca.Function:
    """``f`` as a compiled ``casadi.external`` Function with the same inputs and outputs.

    Without a C compiler: ``f`` itself (CasADi's virtual machine, slower), whatever
    ``fallback`` says, and :func:`note_no_compiler` unless ``quiet``.  Without a usable cache
    folder, or if the build fails, ``fallback=True`` returns ``f`` itself too (a one-line
    note unless ``quiet``), and ``fallback=False`` raises :class:`QmPinError`.
    """
    if compiler() is None:
        if not quiet:
            note_no_compiler()
        return f
    why = ""
    for attempt in range(2):
        try:
            lib = compiled_library(f, key, flags, force=attempt > 0)
        except QmPinError as exc:
            if not fallback:
                raise
            return _fallback(f, str(exc), fallback, quiet)
        try:
            return ca.external(f.name(), str(lib))
        except RuntimeError as exc:  # verified but not loadable (e.g. built elsewhere)
            why = str(exc).strip().splitlines()[-1][:200] if str(exc).strip() else "load failed"
    return _fallback(f, f"{f.name()} does not load ({why})", fallback, quiet)


def _fallback(f: ca.Function, why: str, fallback: bool, quiet: bool) -> ca.Function:
    if not fallback:
        raise QmPinError(f"cannot compile {f.name()}: {why}")
    if not quiet:
        print(f"qm-pin: note: {why}; running {f.name()} on CasADi's virtual machine (slower)",
              file=sys.stderr)
    return f


def compiled_c_library(source: Path, flags: tuple[str, ...] = ("-O3",)):
    """``ctypes.CDLL`` of a C source file, built once and cached by its content.

    Checked and loaded like :func:`compiled`; :class:`QmPinError` if it cannot be built or
    loaded.
    """
    import ctypes

    cc = compiler()
    if cc is None:
        raise QmPinError(f"no C compiler (gcc or cc) found to build {Path(source).name}")
    text = Path(source).read_bytes()
    digest = hashlib.sha256(text + f"{flags}|{machine_key()}".encode()).hexdigest()[:20]
    why = ""
    for attempt in range(2):
        try:
            lib = _library(f"{Path(source).stem}_{digest}.so", cc, flags,
                           lambda lib: _link(cc, flags, Path(source), lib), force=attempt > 0)
        except OSError as exc:  # e.g. the cache folder vanished meanwhile
            raise QmPinError(f"cannot build {Path(source).name}: {exc}") from None
        try:
            return ctypes.CDLL(str(lib))
        except OSError as exc:
            why = str(exc)[:200]
    raise QmPinError(f"cannot load the compiled {Path(source).name} ({why})")


class InPlaceCall:
    """``f`` evaluated in place on preallocated numpy arrays (CasADi ``Function.buffer``).

    ``ins`` / ``outs``: one C-contiguous float64 array per input / output of ``f``, in order
    (a stage-major (N, n) array is CasADi's n x N column-major matrix).  Calling evaluates
    ``f`` on the arrays' current contents and writes its outputs into ``outs``: no copy, no
    allocation.  The arrays are kept alive by this object.
    """

    def __init__(self, f: ca.Function, ins, outs) -> None:
        self.ins, self.outs = list(ins), list(outs)
        self._buf, self._eval = f.buffer()
        for i, a in enumerate(self.ins):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.outs):
            self._buf.set_res(i, memoryview(a))

    def __call__(self) -> None:
        self._eval()


# ---------------------------------------------------------------------- background builds
#: A background build that failed leaves ``<library>.failed`` (its reason, one line): no
#: further background build of that library is started (it runs on the virtual machine)
#: until a foreground build (:func:`compiled`) succeeds and removes it.
FAILED_SUFFIX = ".failed"
_NOTED_FAILED: set[str] = set()
_WORKER = ("import sys; from qm_pin.infra.compile import _build_worker; "
           "sys.exit(_build_worker(sys.argv[1:]))")


def _failed_marker(lib: Path) -> Path:
    return lib.with_name(lib.name + FAILED_SUFFIX)


@lru_cache(maxsize=8)
def code_stamp(*package_dirs: str) -> str:
    """SHA-256 of every Python source under ``package_dirs`` (the packages whose code builds
    a graph): part of every index key, so that changed code never finds an old entry."""
    h = hashlib.sha256()
    for folder in package_dirs:
        for path in sorted(Path(folder).rglob("*.py")):
            h.update(f"{path.relative_to(folder)}\0".encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def _index_path(index_key: str, flags: tuple[str, ...], existing: bool) -> Path:
    digest = hashlib.sha256(f"{index_key}|{flags}|{machine_key()}".encode()).hexdigest()[:24]
    name = f"{digest}.json"
    return cache.existing("index", name) if existing else cache.subfolder("index") / name


def indexed(index_key: str, flags: tuple[str, ...] = EXACT_FLAGS) -> ca.Function | None:
    """The compiled Function recorded under ``index_key`` (:func:`record_index`) if its
    library is in the cache and passes its check, else None (then build the graph)."""
    cc = compiler()
    if cc is None:
        return None
    try:
        record = json.loads(_index_path(index_key, tuple(flags), True).read_text("utf-8"))
        name, function = str(record["library"]), str(record["function"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    lib = cache.existing("compiled", name)
    if cache.check(lib, _versions(cc, tuple(flags))) is None:
        try:
            return ca.external(function, str(lib))
        except RuntimeError:      # verified but not loadable: compiled() rebuilds it
            pass
    return None


def record_index(index_key: str, f: ca.Function, key: str = "",
                 flags: tuple[str, ...] = EXACT_FLAGS) -> None:
    """Record that the graph made from ``index_key`` is ``f`` (its library name, for
    :func:`indexed`); nothing happens if the cache folder cannot be written."""
    data = json.dumps({"library": library_name(f, key, tuple(flags)),
                       "function": f.name()}).encode()
    with contextlib.suppress(OSError, cache.CacheUnavailable):
        cache.atomic_write_bytes(_index_path(index_key, tuple(flags), False), data)


class Background:
    """``f`` served at once, compiled as soon as its library exists.

    :attr:`function` is the library of ``f`` (``key``, ``flags`` as for :func:`compiled`)
    when the cache holds one that passes its check; otherwise ``f`` itself (CasADi's virtual
    machine) while a detached process builds the library, at low priority, for the next run
    (:func:`qm_pin.infra.interrupt.detached`: it outlives this process, unless a signal stops
    this one).  :meth:`poll` swaps the library in once it is there.  With
    :data:`EXACT_FLAGS` the swap changes no result.  Nothing is started without a C
    compiler, in a private cache folder (it ends with this process), while another process
    builds the same library, or after a background build of it failed (one note).
    """

    def __init__(self, f: ca.Function, key: str = "",
                 flags: tuple[str, ...] = EXACT_FLAGS) -> None:
        self.vm = self.function = f
        self.compiled = False
        self.started = False          #: this process started the build
        self._places: list[Path] = []
        cc = compiler()
        if cc is None:
            return
        self._versions = _versions(cc, tuple(flags))
        name = library_name(f, key, tuple(flags))
        self._places = [cache.existing("compiled", name)]
        if self.poll():
            return
        try:
            if cache.usable_root() != cache.cache_root():
                return
            lib = cache_dir() / name
        except (cache.CacheUnavailable, OSError):
            return
        if lib not in self._places:
            self._places.append(lib)
            if self.poll():
                return
        self._start(lib, cc, tuple(flags))

    def poll(self) -> bool:
        """True if :attr:`function` is the compiled library (swapped in now if it is ready)."""
        if self.compiled:
            return True
        for lib in self._places:
            if not cache.stamp_path(lib).exists():        # written last: cheap to ask
                continue
            if cache.check(lib, self._versions) is None:
                try:
                    self.function = ca.external(self.vm.name(), str(lib))
                except RuntimeError:      # verified but not loadable: compiled() rebuilds it
                    continue
                self.compiled = True
                return True
        return False

    def _start(self, lib: Path, cc: str, flags: tuple[str, ...]) -> None:
        failed = _failed_marker(lib)
        if failed.exists():
            if lib.name not in _NOTED_FAILED:
                _NOTED_FAILED.add(lib.name)
                try:
                    why = failed.read_text(encoding="utf-8", errors="replace").strip()[:200]
                except OSError:
                    why = "reason unreadable"
                cache.note(f"a background build of {lib.name} failed ({why}); "
                           f"{self.vm.name()} runs on CasADi's virtual machine")
            return
        if cache.build_busy(lib):
            return
        spec = lib.with_name(f"{cache.temp_prefix(lib.name)}casadi")
        try:
            spec.write_text(self.vm.serialize(), encoding="utf-8")
            env = dict(os.environ, PYTHONPATH=os.pathsep.join(
                [str(Path(__file__).resolve().parents[2])]
                + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
            proc = subprocess.Popen([sys.executable, "-c", _WORKER, str(spec), str(lib), cc,
                                     *flags], stdin=subprocess.DEVNULL,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    start_new_session=True, close_fds=True, env=env)
        except OSError:
            spec.unlink(missing_ok=True)
            return
        interrupt.detached(proc)
        self.started = True


def _build_worker(argv: list[str]) -> int:
    """The detached builder of :class:`Background`: ``spec lib cc flags...`` (``spec`` the
    serialised Function, removed once read).  Builds ``lib`` like :func:`compiled`; on an
    error writes ``lib.failed``; a signal stops it (and its compiler) cleanly."""
    spec, lib, cc, flags = Path(argv[0]), Path(argv[1]), argv[2], tuple(argv[3:])
    with contextlib.suppress(OSError):
        os.nice(10)
    with interrupt.handling_signals(then_default=True):
        try:
            f = ca.Function.deserialize(spec.read_text(encoding="utf-8"))
            spec.unlink(missing_ok=True)
            _ensure(lib, cc, flags, lambda: _build_function(f, cc, flags, lib))
        except interrupt.Interrupted:
            return 1
        except Exception as exc:
            why = " ".join(str(exc).split())[:300] or type(exc).__name__
            with contextlib.suppress(OSError):
                cache.atomic_write_bytes(_failed_marker(lib), why.encode())
            return 1
        finally:
            spec.unlink(missing_ok=True)
    return 0
