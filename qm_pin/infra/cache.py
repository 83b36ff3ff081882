"""The on-disk cache of built artefacts: where it is, and how an artefact is trusted.

One home for the cache rules of the project (see ``docs/reliability.md``, "The compile
cache").  Users of the cache are :mod:`qm_pin.infra.compile` (shared libraries of generated C code)
and :mod:`qm_pin.model.pincasadi` (the C++ generator executable and the serialised CasADi Functions
of each URDF).

* **Where.** :func:`cache_root` is ``$QM_PIN_CACHE_DIR``, else ``$XDG_CACHE_HOME/qm-pin``,
  else ``~/.cache/qm-pin``.  :func:`usable_root` is that folder if it can be created and
  written to; otherwise (a file, read-only, not creatable) a private temporary folder of
  this process, announced by one line on stderr, and removed when the process ends.
* **Trust.** Every artefact ``X`` is written beside a stamp ``X.stamp.json`` holding its size,
  its SHA-256 and the versions it was built with (:func:`version_stamp`: qm-pin, CasADi,
  Pinocchio, the cache format, plus what its builder adds, e.g. compiler flags).
  :func:`check` compares all of them BEFORE the artefact is dlopen-ed, executed or
  deserialised; any difference (missing, truncated, altered, other version) means "rebuild".
* **Concurrency.** Artefacts are built under a temporary name in the same folder and renamed
  into place (stamp last), under an exclusive :func:`build_lock`, so a reader never sees a
  partial file and two processes building the same artefact at once give equal results.
  Temporaries left by a killed process are removed by the next build in that folder.
"""

from __future__ import annotations

import atexit
import fcntl
import hashlib
import json
import os
import shutil
import sys
import tempfile
from contextlib import contextmanager
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from .errors import QmPinError

#: Bump when the meaning of any cached artefact changes: every older artefact is rebuilt.
CACHE_FORMAT = "3"
STAMP_SUFFIX = ".stamp.json"
#: Every temporary file or folder in the cache is named ``TEMP_MARK<pid>-...``.
TEMP_MARK = ".qm-pin-tmp-"
#: A temporary of a process that no longer runs is removed once it is this old (s): a process
#: of another machine sharing the cache folder may still be writing a younger one.
STALE_AFTER_S = 3600.0


class CacheUnavailable(QmPinError):
    """Neither the cache folder nor a private temporary folder can be used."""


def cache_root() -> Path:
    """``$QM_PIN_CACHE_DIR``, else ``$XDG_CACHE_HOME/qm-pin``, else ``~/.cache/qm-pin``."""
    if os.environ.get("QM_PIN_CACHE_DIR"):
        return Path(os.environ["QM_PIN_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "qm-pin"


def _writable(folder: Path) -> str | None:
    """None if ``folder`` exists (created if needed) and a file can be written in it, else why."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=temp_prefix("probe"))
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    return None


#: Requested root -> folder used instead (this process), so the warning is printed once.
_FALLBACK: dict[Path, Path] = {}


def usable_root() -> Path:
    """:func:`cache_root` if usable, else a private temporary folder (one warning on stderr).

    Raises :class:`CacheUnavailable` if no folder at all can be written (callers then run
    without the cache, e.g. on CasADi's virtual machine).
    """
    root = cache_root()
    if root in _FALLBACK:
        return _FALLBACK[root]
    why = _writable(root)
    return root if why is None else _private(root, root, why)


def existing(name: str, *parts: str) -> Path:
    """``cache_root() / name / parts``, without creating anything: an artefact that passes
    its check there is used even when the folder cannot be written (e.g. read-only)."""
    return cache_root().joinpath(name, *parts)


def subfolder(name: str) -> Path:
    """``usable_root() / name``, created (falls back like :func:`usable_root`)."""
    path = usable_root() / name
    why = _writable(path)
    if why is None:
        return path
    path = _private(cache_root(), path, why) / name  # e.g. a stray file named like it
    path.mkdir(parents=True, exist_ok=True)
    return path


def _private(root: Path, unusable: Path, why: str) -> Path:
    """A private temporary folder used instead of ``root`` by this process (warned once)."""
    try:
        private = Path(tempfile.mkdtemp(prefix="qm-pin-cache-"))
    except OSError as exc:
        raise CacheUnavailable(f"cache folder {unusable} is unusable ({why}) and no "
                               f"temporary folder can be made ({exc.strerror})") from None
    atexit.register(shutil.rmtree, private, ignore_errors=True)
    _FALLBACK[root] = private
    print(f"qm-pin: warning: cache folder {unusable} is unusable ({why}); using the private "
          f"temporary folder {private} for this run (set QM_PIN_CACHE_DIR to fix)",
          file=sys.stderr)
    return private


def temp_prefix(label: str) -> str:
    """Prefix of a temporary name of this process (for ``tempfile.mkstemp``/``mkdtemp``)."""
    return f"{TEMP_MARK}{os.getpid()}-{label}."


def temp_path(final: Path) -> Path:
    """A temporary name of this process in the folder of ``final``."""
    return final.with_name(f"{temp_prefix(final.name)}tmp")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. another user's process
        return True
    return True


def remove_stale_temporaries(folder: Path, older_than_s: float = STALE_AFTER_S) -> list[Path]:
    """Remove temporaries left in ``folder`` by processes that died (killed mid-build)."""
    import time

    removed = []
    try:
        entries = list(folder.glob(TEMP_MARK + "*"))
    except OSError:
        return removed
    now = time.time()
    for path in entries:
        try:
            pid = int(path.name[len(TEMP_MARK):].split("-", 1)[0])
            if _alive(pid) or now - path.lstat().st_mtime < older_than_s:
                continue
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
            removed.append(path)
        except (ValueError, OSError):
            continue
    return removed


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "none"


@lru_cache(maxsize=1)
def _base_stamp() -> tuple[tuple[str, str], ...]:
    from ._version import __version__

    import casadi

    return (("cache_format", CACHE_FORMAT), ("qm_pin", __version__),
            ("casadi", casadi.__version__), ("pin", _version("pin")))


def version_stamp(**extra: object) -> dict[str, str]:
    """Versions an artefact depends on: qm-pin, CasADi, Pinocchio, cache format, + ``extra``."""
    out = dict(_base_stamp())
    out.update({k: str(v) for k, v in extra.items()})
    return out


def stamp_path(artefact: Path) -> Path:
    return artefact.with_name(artefact.name + STAMP_SUFFIX)


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary name in the same folder (fsync, rename).

    Kept apart from :mod:`qm_pin.infra.atomic` on purpose: its temporary carries the cache's
    prefix (:func:`temp_prefix`), so the next build removes what a killed one left, and the
    file is made world-readable like the rest of the shared cache.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=temp_prefix(path.name))
    try:
        os.fchmod(fd, 0o644)  # mkstemp makes 0600; the cache is shared like any cache
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def stamp_record(artefact: Path, versions: dict[str, str]) -> dict:
    """The stamp of ``artefact`` as it is now on disk (size, sha256) with ``versions``."""
    return {"file": artefact.name, "size": artefact.stat().st_size,
            "sha256": sha256_of(artefact), "versions": versions}


def write_stamp(artefact: Path, versions: dict[str, str]) -> None:
    """Write the stamp of ``artefact`` (call after ``artefact`` is in its final place)."""
    record = stamp_record(artefact, versions)
    atomic_write_bytes(stamp_path(artefact), json.dumps(record, indent=1).encode())
    _VERIFIED.pop(artefact, None)


#: artefact -> (inode, size, mtime_ns) of the last file that passed :func:`check`.
_VERIFIED: dict[Path, tuple[int, int, int]] = {}


def _identity(path: Path) -> tuple[int, int, int]:
    st = path.stat()
    return st.st_ino, st.st_size, st.st_mtime_ns


def check(artefact: Path, versions: dict[str, str]) -> str | None:
    """None if ``artefact`` matches its stamp and ``versions``; else why not (one phrase).

    The hash is computed once per process for an unchanged file (same inode, size, mtime).
    """
    try:
        if not artefact.is_file():
            return "missing"
    except OSError as exc:  # e.g. a folder on the way that cannot be read
        return exc.strerror or "unreadable"
    try:
        record = json.loads(stamp_path(artefact).read_text(encoding="utf-8"))
        size, digest, built = int(record["size"]), str(record["sha256"]), record["versions"]
    except FileNotFoundError:
        return "no stamp"
    except (OSError, ValueError, KeyError, TypeError):
        return "unreadable stamp"
    if built != versions:
        diff = sorted(k for k in set(built) | set(versions) if built.get(k) != versions.get(k))
        return "built with other versions (" + ", ".join(
            f"{k} {built.get(k)} != {versions.get(k)}" for k in diff) + ")"
    try:
        ident = _identity(artefact)
        if ident[1] != size:
            return f"size {ident[1]} bytes, stamp says {size}"
        if _VERIFIED.get(artefact) == ident:
            return None
        if sha256_of(artefact) != digest:
            return "content differs from its SHA-256"
    except OSError as exc:
        return exc.strerror or "unreadable"
    _VERIFIED[artefact] = ident
    return None


def discard(artefact: Path) -> None:
    """Remove ``artefact`` and its stamp (a corrupt or stale entry)."""
    _VERIFIED.pop(artefact, None)
    for p in (stamp_path(artefact), artefact):
        try:
            p.unlink()
        except FileNotFoundError:
            pass
        except IsADirectoryError:
            shutil.rmtree(p, ignore_errors=True)


def note(message: str) -> None:
    """One line on stderr about the cache (a corrupt entry rebuilt, a fallback taken)."""
    print(f"qm-pin: note: {message}", file=sys.stderr)


def build_busy(artefact: Path) -> bool:
    """True if a process holds :func:`build_lock` of ``artefact`` now (a build under way)."""
    lock_path = artefact.with_name(artefact.name + ".lock")
    try:
        lock = open(lock_path, "a")
    except OSError:
        return False
    with lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(lock, fcntl.LOCK_UN)
    return False


@contextmanager
def build_lock(artefact: Path):
    """Exclusive lock (``artefact.lock``) held while ``artefact`` is checked and built."""
    lock_path = artefact.with_name(artefact.name + ".lock")
    with open(lock_path, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        remove_stale_temporaries(artefact.parent)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
