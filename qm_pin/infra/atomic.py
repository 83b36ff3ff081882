"""Atomic outputs: every file qm-pin writes goes through this module.

A file is written to a temporary name in its own folder (``.NAME.PID-TOKEN.tmpSUFFIX``, the
suffix kept so that numpy and matplotlib see the right format), flushed and ``fsync``-ed,
then renamed over the final name with :func:`os.replace` (atomic on POSIX), and the folder
is ``fsync``-ed.  On any exception -- KeyboardInterrupt and the CLI's SIGTERM included --
the temporary file is removed and the previous file of that name is left untouched.  A
reader therefore sees either the old complete file or the new complete file, never a mix.

A run that writes several files commits them as one :class:`OutputSet`: the whole set is
written into a fresh sibling folder (``.NAME.qm-pin-new-PID-XXXXXXXX`` beside ``NAME``), the
entries of the old folder that the new set does not replace are carried over as hard links,
and the two folders are exchanged by one ``renameat2(RENAME_EXCHANGE)`` with SIGINT and
SIGTERM deferred (:func:`qm_pin.infra.interrupt.signals_deferred`).  Whoever opens
``NAME/summary.json`` -- with any tool, at any moment -- finds the whole old set or the whole
new one.  See ``docs/reliability.md`` ("Outputs") for the fall-backs (two renames with
recovery on the next run where the file system cannot exchange; file by file where the
folder cannot be swapped: the current folder, a mount point).

Functions: :func:`atomic_path` (context manager yielding the temporary path),
:func:`write_bytes`, :func:`write_text`, :func:`save_json`, :func:`save_npz`,
:func:`savefig`; :func:`is_temporary` tells whether a name is one of these temporaries.
Every rename goes through :func:`_rename` (one place, which the fault-injection tests
interrupt at each call).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import re
import secrets
import shutil
import stat
from collections.abc import Iterator, Mapping
from pathlib import Path, PurePath

from .errors import QmPinError
from .interrupt import check as check_interrupted
from .interrupt import note_committed, signals_deferred

#: Marker in every temporary name (``.results.npz.1234-9f3a.tmp.npz``).
TEMP_MARK = ".tmp"
_TEMP_RE = re.compile(r"^\..+\.\d+-[0-9a-f]{8}\.tmp(\.[A-Za-z0-9]+)?$")

#: Longest part of the final name kept in a temporary name (bytes): a final name that the
#: file system accepts (<= 255 bytes) must not give a temporary name that it refuses.
_BASE_MAX = 180

#: Temporary files of this process not yet renamed or removed (for diagnostics and tests).
_LIVE: set[Path] = set()


class OutputError(QmPinError):
    """An output file or folder cannot be written (the message names it and the reason)."""


def is_temporary(name: str | Path) -> bool:
    """True when ``name`` is a temporary name made by this module."""
    return bool(_TEMP_RE.match(Path(name).name))


def live_temporaries() -> set[Path]:
    """Temporary files of this process that exist right now (normally empty)."""
    return {p for p in _LIVE if p.exists()}


def _base(name: str) -> str:
    """``name`` cut to :data:`_BASE_MAX` bytes (for the names derived from it)."""
    return name if len(name.encode()) <= _BASE_MAX else \
        name.encode()[:_BASE_MAX].decode("utf-8", "ignore")


def temporary_name(path: Path) -> Path:
    """A fresh temporary name beside ``path`` that keeps its last suffix."""
    suffix = path.suffix if re.fullmatch(r"\.[A-Za-z0-9]{1,16}", path.suffix) else ""
    return path.with_name(f".{_base(path.name)}.{os.getpid()}-{secrets.token_hex(4)}"
                          f"{TEMP_MARK}{suffix}")


# ----------------------------------------------------------------------------- renames
RENAME_EXCHANGE = 2   # renameat2's flag, <linux/fs.h>
_AT_FDCWD = -100
#: errno of a renameat2 flag that the kernel, the C library or the file system lacks.
_UNSUPPORTED = {errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP}
_RENAMEAT2: list = []   # the C library's renameat2 (None: absent), looked up once


def _renameat2(src: Path, dst: Path, flags: int) -> None:
    if not _RENAMEAT2:
        try:
            fn = ctypes.CDLL(None, use_errno=True).renameat2
            fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                           ctypes.c_uint]
            fn.restype = ctypes.c_int
        except (AttributeError, OSError):
            fn = None
        _RENAMEAT2.append(fn)
    fn = _RENAMEAT2[0]
    if fn is None:
        raise OSError(errno.ENOSYS, "renameat2 is not available", str(src))
    if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) != 0:
        code = ctypes.get_errno()
        raise OSError(code, os.strerror(code), str(src), None, str(dst))


def _rename(src: Path, dst: Path, how: str = "replace") -> None:
    """Every rename of this module: ``replace`` (:func:`os.replace`), ``exchange`` (swap two
    existing names at once, ``renameat2(RENAME_EXCHANGE)``), ``move`` (:func:`os.rename`,
    onto nothing or an empty folder)."""
    if how == "exchange":
        _renameat2(src, dst, RENAME_EXCHANGE)
    elif how == "move":
        os.rename(src, dst)
    else:
        os.replace(src, dst)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems refuse fsync on a directory
        pass
    finally:
        os.close(fd)


def _remove(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass
    except OSError:
        return
    _LIVE.discard(path)


def _prepare_folder(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"cannot create output folder {folder}: a file of that name "
                          "exists") from None
    except OSError as exc:
        raise OutputError(f"cannot create output folder {folder}: {exc.strerror}") from None
    if not folder.is_dir():
        raise OutputError(f"output folder {folder} is not a folder")


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    The caller writes the whole file to the yielded path (and closes it).  On any exception
    the temporary file is removed and ``path`` is unchanged.

    Inside an open :class:`OutputSet` whose folder (or whose ``files``) holds ``path``, the
    file goes into the set instead and appears with the rest of the set at its commit.
    """
    check_interrupted()  # nothing is written once a signal has arrived
    path = Path(path)
    target, owner = _route(path)
    done = False
    try:
        _prepare_folder(target.parent)
        tmp = temporary_name(target)
        _LIVE.add(tmp)
        try:
            yield tmp
            if not tmp.exists():
                raise OutputError(f"nothing was written for {path}")
            _fsync_file(tmp)
            if owner is None:
                with signals_deferred():
                    _rename(tmp, target)
                    _LIVE.discard(tmp)
            else:  # still hidden in the set: it appears at the set's commit
                _rename(tmp, target)
                _LIVE.discard(tmp)
            _fsync_dir(target.parent)
            done = True
        except OSError as exc:
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
        finally:
            _remove(tmp)
    finally:
        if owner is not None and not done:
            owner._unplace(target)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``Path(path)``."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    return Path(path)


def write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns ``Path(path)``."""
    return write_bytes(path, text.encode(encoding))


def json_text(obj) -> str:
    """The JSON text qm-pin writes (indent 2, a final newline)."""
    return json.dumps(obj, indent=2) + "\n"


def save_json(path: str | Path, obj) -> Path:
    """Write ``obj`` as JSON (indent 2) to ``path`` atomically."""
    return write_text(path, json_text(obj))


def save_npz(path: str | Path, arrays: Mapping, compressed: bool = False) -> Path:
    """``numpy.savez`` (or ``savez_compressed``) of ``arrays`` to ``path`` atomically."""
    import numpy as np

    path = Path(path)
    if path.suffix != ".npz":
        raise OutputError(f"an .npz file name is needed, got {path.name}")
    save = np.savez_compressed if compressed else np.savez
    with atomic_path(path) as tmp:
        save(tmp, **arrays)
    return path


def savefig(fig, path: str | Path, **kwargs) -> Path:
    """``fig.savefig(path, **kwargs)`` atomically (the format from ``path``'s suffix)."""
    path = Path(path)
    kwargs.setdefault("format", path.suffix.lstrip(".") or None)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kwargs)
    return path


# ----------------------------------------------------------------------------- output sets
#: Sibling folders of a swap: ``new`` (the set being written; after the exchange, the old set
#: on its way out) and ``old`` (the old set moved aside by the two-rename fall-back).
_SIBLING_RE = re.compile(r"^\.(?P<base>.+)\.qm-pin-(?P<kind>new|old)-(?P<pid>\d+)-[0-9a-f]{8}$")
#: A swap carries at most this many entries of the old folder into the new one (hard links);
#: a folder holding more is committed file by file instead (docs/reliability.md).
MAX_CARRIED = 10_000

#: Root output sets open now, innermost last (a nested set joins the one that covers it).
_ROOTS: list["OutputSet"] = []


class _CannotCarry(Exception):
    """An entry of the old folder cannot be carried into the new one by a hard link."""


def _real(path: Path) -> Path:
    return Path(os.path.realpath(path))


def _within(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _sibling(real: Path, kind: str) -> Path:
    return real.with_name(f".{_base(real.name)}.qm-pin-{kind}-{os.getpid()}-"
                          f"{secrets.token_hex(4)}")


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process
        return True
    return True


def _remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)
    _LIVE.discard(path)


def recover(folder: str | Path) -> None:
    """Finish what a killed commit into ``folder`` left behind (done by every new set there).

    A ``new`` sibling of a dead process is a set never committed, or the old set it had
    already exchanged out: removed.  An ``old`` sibling (the two-rename fall-back, killed
    between its renames) is put back if ``folder`` is missing, else removed.
    """
    real = _real(Path(folder))
    try:
        entries = list(os.scandir(real.parent))
    except OSError:
        return
    for entry in entries:
        m = _SIBLING_RE.match(entry.name)
        if not m or m["base"] != _base(real.name) or _pid_alive(int(m["pid"])):
            continue
        path = Path(entry.path)
        if m["kind"] == "old" and not os.path.lexists(real):
            with contextlib.suppress(OSError):
                _rename(path, real, "move")
                continue
        _remove_tree(path)


def _swappable(real: Path) -> bool:
    """True when ``real`` can be replaced as a whole: not the current folder or one holding
    it (a shell there would be left in a removed folder), not ``/``, not a mount point."""
    try:
        cwd = _real(Path.cwd())
    except OSError:
        cwd = None
    if real.parent == real or (cwd is not None and _within(cwd, real)):
        return False
    if real.is_dir():
        with contextlib.suppress(OSError):
            return os.stat(real).st_dev == os.stat(real.parent).st_dev
        return False
    return True


def _carry(old: Path, new: Path, rel: PurePath, stale: set[PurePath], device: int,
           count: list[int]) -> None:
    """Hard-link into ``new`` every entry of ``old`` that the new set neither writes nor
    drops (``stale``); folders are recreated and their contents linked."""
    with os.scandir(old) as it:
        entries = list(it)
    for entry in entries:
        r = rel / entry.name
        if r in stale or is_temporary(entry.name):
            continue
        count[0] += 1
        if count[0] > MAX_CARRIED:
            raise _CannotCarry(f"more than {MAX_CARRIED} entries")
        dst = new / entry.name
        st = entry.stat(follow_symlinks=False)
        if os.path.lexists(dst):  # the new set's own entry wins; merge folders
            if stat.S_ISDIR(st.st_mode) and dst.is_dir() and not dst.is_symlink():
                _carry(Path(entry.path), dst, r, stale, device, count)
            continue
        try:
            if stat.S_ISLNK(st.st_mode):
                os.symlink(os.readlink(entry.path), dst)
            elif stat.S_ISDIR(st.st_mode):
                if st.st_dev != device:
                    raise _CannotCarry(f"{entry.path} is a mount point")
                os.mkdir(dst)
                _carry(Path(entry.path), dst, r, stale, device, count)
                os.chmod(dst, stat.S_IMODE(st.st_mode))
            elif stat.S_ISREG(st.st_mode):
                os.link(entry.path, dst)
            else:
                raise _CannotCarry(f"{entry.path} is not a file or a folder")
        except OSError as exc:
            raise _CannotCarry(f"{entry.path}: {exc.strerror or exc}") from None


def _fsync_tree(folder: Path) -> None:
    for dirpath, _, names in os.walk(folder):
        for name in names:
            path = Path(dirpath) / name
            if not path.is_symlink():
                _fsync_file(path)
        _fsync_dir(Path(dirpath))


def _route(path: Path) -> tuple[Path, "OutputSet | None"]:
    """Where a write of ``path`` goes now: into the open set that holds it, else ``path``."""
    if not _ROOTS:
        return path, None
    real = _real(path)
    for root in reversed(_ROOTS):
        if real in root._placed:
            return path, None  # a path the set handed out: write it as it is
        if real in root._file_tmps or (root._folder_real is not None
                                       and _within(real, root._folder_real)):
            return root._place(path), root
    return path, None


class OutputSet:
    """Files of one run, written aside and committed together: the whole set or nothing.

    ::

        with OutputSet(out) as outs:
            save_npz(outs.stage("results.npz"), arrays)    # written aside
            save_json(outs.stage("summary.json"), summary)
        # here out/ holds the new set; after an exception it holds the old one, untouched

    :meth:`stage` returns the path to write a final name to; any other write into
    ``folder`` (or to one of ``files``, single files elsewhere such as a ``--json`` report)
    while the set is open joins it too (:func:`atomic_path`), and so does a set opened
    inside it on ``folder`` or a subfolder (it commits with this one).  The commit
    (:meth:`commit`, run by ``__exit__``) swaps the folder as described in the module
    docstring; the entries of the old folder that the new set does not write are kept
    (hard links), except the ``stale`` names (relative paths: an older run's partial files,
    a ``track`` folder of another trajectory), which the new set drops.

    The block ends with a commit when it ends normally, or -- for the outermost set -- on a
    :class:`qm_pin.infra.errors.QmPinError` other than :class:`OutputError` (a failed run raises
    it after it wrote its partial results).  Any other exception (a signal, a bug, a write
    that failed) discards everything written and leaves the folder as it was; so does a
    nested set for any exception inside it.  Nothing written: no commit, nothing changes.
    """

    def __init__(self, folder: str | Path | None = None, stale: tuple[str, ...] = (),
                 files: tuple[str | Path, ...] = ()):
        check_interrupted()
        self.folder = None if folder is None else Path(folder)
        self.stale = tuple(stale)
        self.files = tuple(Path(f) for f in files)
        self.committed = False
        self._staged: dict[Path, Path] = {}     # final -> path handed out by stage()
        covering = None
        if self.folder is not None:
            real = _real(self.folder)
            covering = next((r for r in reversed(_ROOTS) if r._folder_real is not None
                             and _within(real, r._folder_real)), None)
        if covering is not None:            # a part of an enclosing set
            self.root = covering
            self._mark = len(covering._order)
            rel = PurePath(os.path.relpath(real, covering._folder_real))
            covering._stale |= {PurePath(os.path.normpath(rel / n)) for n in self.stale}
            for f in self.files:
                covering._add_file(f)
            return
        self.root = self
        self._folder_real = None if self.folder is None else _real(self.folder)
        self._stale = {PurePath(n) for n in self.stale}
        self._placed: dict[Path, Path] = {}      # real path handed out -> real final path
        self._order: list[Path] = []             # paths handed out, in order
        self._file_tmps: dict[Path, Path] = {}   # real final of an extra file -> temporary
        self._staging: Path | None = None
        self._swap = False
        for f in self.files:
            self._add_file(f)
        if self._folder_real is not None:
            _prepare_parent(self.folder, self._folder_real)
            self._swap = _swappable(self._folder_real)
            if self._swap:
                recover(self._folder_real)

    # --------------------------------------------------------------- where files go
    def _add_file(self, path: Path) -> None:
        real = _real(path)
        if self._folder_real is not None and _within(real, self._folder_real):
            return  # inside the folder: part of it anyway
        if real not in self._file_tmps:
            tmp = temporary_name(real)
            self._file_tmps[real] = tmp
            self._placed[_real(tmp)] = real

    def _place(self, final: Path) -> Path:
        """The path where ``final`` (in the folder or one of ``files``) is written now."""
        real = _real(final)
        if real in self._file_tmps:
            path = self._file_tmps[real]
            _prepare_folder(real.parent)
        else:
            if self._swap and self._staging is None:
                self._make_staging()
            if self._swap:
                path = self._staging / os.path.relpath(real, self._folder_real)
                path.parent.mkdir(parents=True, exist_ok=True)
            else:
                _prepare_folder(real.parent)
                path = temporary_name(real)
            self._placed[_real(path)] = real
        _LIVE.add(path)
        self._order.append(path)
        return path

    def _unplace(self, path: Path) -> None:
        """A write to ``path`` (from :meth:`_place`) failed: forget it."""
        real = _real(path)
        if self._placed.get(real) not in self._file_tmps:
            self._placed.pop(real, None)
        with contextlib.suppress(ValueError):
            self._order.remove(path)

    def _make_staging(self) -> None:
        real = self._folder_real
        try:
            real.parent.mkdir(parents=True, exist_ok=True)
            staging = _sibling(real, "new")
            staging.mkdir()
        except OSError:  # the folder's parent is not writable: commit file by file
            self._swap = False
            return
        _LIVE.add(staging)
        self._staging = staging

    def stage(self, name: str) -> Path:
        """The path to write ``folder / name`` to; it takes that name at the commit."""
        if self.folder is None:
            raise OutputError("a set without a folder has no names to stage")
        final = self.folder / name
        if final.parent != self.folder:
            raise OutputError(f"{name}: an output set holds plain file names only")
        if final not in self._staged:
            self._staged[final] = self.root._place(final)
        return self._staged[final]

    def final(self, name: str) -> Path:
        return self.folder / name

    # --------------------------------------------------------------- commit
    def commit(self) -> dict[str, Path]:
        """Put the whole set in place (signals deferred); the final paths of :meth:`stage`."""
        finals = {f.name: f for f in self._staged}
        if self.root is not self or self.committed:
            return finals
        check_interrupted()
        missing = [str(self._placed.get(_real(p), p)) for p in self._order
                   if not os.path.lexists(p)]
        if missing:
            raise OutputError(f"nothing was written for {', '.join(missing)}")
        if not self._order:
            return finals
        try:
            if self._staging is not None:
                self._commit_swap()
            else:
                self._commit_in_place()
        except OSError as exc:
            raise OutputError(f"cannot write into {self.folder or self.files[0]}: "
                              f"{exc.strerror or exc}") from None
        return finals

    def _written(self) -> list[tuple[Path, Path]]:
        """(path written, real final path) of the folder's files, in order."""
        return [(p, self._placed[_real(p)]) for p in self._order
                if self._placed.get(_real(p)) not in self._file_tmps]

    def _extra_renames(self) -> list[tuple[Path, Path]]:
        return [(tmp, final) for final, tmp in self._file_tmps.items()
                if os.path.lexists(tmp)]

    def _done(self) -> None:
        self.committed = True
        note_committed(str(self.folder) if self.folder is not None else
                       ", ".join(map(str, self.files)))

    def _commit_swap(self) -> None:
        staging, real = self._staging, self._folder_real
        if real.is_dir():
            try:
                _carry(real, staging, PurePath(), self._stale, os.stat(real).st_dev, [0])
            except _CannotCarry:
                self._commit_in_place()
                return
            os.chmod(staging, stat.S_IMODE(os.stat(real).st_mode))
        _fsync_tree(staging)
        for tmp, _ in self._extra_renames():
            _fsync_file(tmp)
        check_interrupted()
        with signals_deferred():
            aside = _swap_in(staging, real)
            self._staging = None
            _LIVE.discard(staging)
            for tmp, final in self._extra_renames():
                _rename(tmp, final)
                _LIVE.discard(tmp)
            self._done()
        _fsync_dir(real.parent)
        if aside is not None:
            _remove_tree(aside)

    def _commit_in_place(self) -> None:
        """File by file (a folder that cannot be swapped), renames with signals deferred."""
        pairs = self._written()
        for src, _ in pairs:
            _fsync_file(src)
        for tmp, _ in self._extra_renames():
            _fsync_file(tmp)
        check_interrupted()
        finals = {final for _, final in pairs}
        with signals_deferred():
            for src, final in pairs:
                final.parent.mkdir(parents=True, exist_ok=True)
                _rename(src, final)
                _LIVE.discard(src)
            for rel in sorted(self._stale) if self._folder_real is not None else ():
                old = self._folder_real / rel
                if any(_within(f, old) for f in finals):
                    continue
                if old.is_dir() and not old.is_symlink():
                    shutil.rmtree(old, ignore_errors=True)
                else:
                    with contextlib.suppress(FileNotFoundError):
                        old.unlink()
            for tmp, final in self._extra_renames():
                _rename(tmp, final)
                _LIVE.discard(tmp)
            self._done()
        for folder in {final.parent for _, final in pairs + self._extra_renames()}:
            _fsync_dir(folder)

    # --------------------------------------------------------------- discard
    def discard(self) -> None:
        """Remove everything written for the set and not committed (the folder is left as
        it was)."""
        if self.root is not self:
            self._discard_part()
            return
        if self._staging is not None:
            _remove_tree(self._staging)
            self._staging = None
        if not self.committed:
            for path in self._order:
                _remove(path)
        for tmp in self._file_tmps.values():
            _remove(tmp)
        self._order.clear()

    def _discard_part(self) -> None:
        """A nested set that failed: remove what was written into its folder since it
        opened."""
        root, mine = self.root, _real(self.folder)
        keep = root._order[:self._mark]
        for path in root._order[self._mark:]:
            final = root._placed.get(_real(path))
            if final is None or final in root._file_tmps or not _within(final, mine):
                keep.append(path)
                continue
            with contextlib.suppress(OSError):
                path.unlink()
            root._placed.pop(_real(path), None)
            _LIVE.discard(path)
        root._order[:] = keep

    def __enter__(self) -> "OutputSet":
        if self.root is self:
            _ROOTS.append(self)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        from .errors import QmPinError

        if self.root is not self:
            if exc_type is not None:
                self._discard_part()
            return
        try:
            if exc_type is None or (isinstance(exc, QmPinError)
                                    and not isinstance(exc, OutputError)):
                if not self.committed:
                    self.commit()
        finally:
            with contextlib.suppress(ValueError):
                _ROOTS.remove(self)
            self.discard()


def _swap_in(staging: Path, real: Path) -> Path | None:
    """Put the folder ``staging`` at ``real``; the path now holding the old folder (None if
    there was none).  One exchange where the file system has it, else two renames (a kill
    between them is mended by :func:`recover`)."""
    if not os.path.lexists(real):
        try:
            _rename(staging, real, "move")
            return None
        except OSError as exc:  # created meanwhile by someone else
            if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise
    try:
        _rename(staging, real, "exchange")
        return staging
    except OSError as exc:
        if exc.errno not in _UNSUPPORTED:
            raise
    aside = _sibling(real, "old")
    _rename(real, aside, "move")
    try:
        _rename(staging, real, "move")
    except OSError:
        _rename(aside, real, "move")
        raise
    return aside


def _prepare_parent(folder: Path, real: Path) -> None:
    """The folder of a set: a folder if it exists, else its parent creatable."""
    if os.path.lexists(real) and not real.is_dir():
        raise OutputError(f"output folder {folder} is not a folder")
    if not real.exists():
        _prepare_folder(real.parent)
