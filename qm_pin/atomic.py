"""Atomic outputs: every file qm-pin writes goes through this module.

A file is written to a temporary name in its own folder (``.NAME.PID-TOKEN.tmpSUFFIX``, the
suffix kept so that numpy and matplotlib see the right format), flushed and ``fsync``-ed,
then renamed over the final name with :func:`os.replace` (atomic on POSIX), and the folder
is ``fsync``-ed.  On any exception -- KeyboardInterrupt and the CLI's SIGTERM included --
the temporary file is removed and the previous file of that name is left untouched.  A
reader therefore sees either the old complete file or the new complete file, never a mix.

A run that writes several files commits them as one :class:`OutputSet`: each file is
staged under a temporary name, and the renames are done together with SIGINT and SIGTERM
deferred (:func:`qm_pin.interrupt.signals_deferred`, a few microseconds), so a signal
never leaves a new ``results.npz`` beside an old ``summary.json``.  See
``docs/reliability.md`` ("Outputs").

Functions: :func:`atomic_path` (context manager yielding the temporary path),
:func:`write_bytes`, :func:`write_text`, :func:`save_json`, :func:`save_npz`,
:func:`savefig`; :func:`is_temporary` tells whether a name is one of these temporaries.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
from collections.abc import Iterator, Mapping
from pathlib import Path

from .errors import QmPinError
from .interrupt import check as check_interrupted
from .interrupt import signals_deferred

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


def temporary_name(path: Path) -> Path:
    """A fresh temporary name beside ``path`` that keeps its last suffix."""
    suffix = path.suffix if re.fullmatch(r"\.[A-Za-z0-9]{1,16}", path.suffix) else ""
    base = path.name if len(path.name.encode()) <= _BASE_MAX else \
        path.name.encode()[:_BASE_MAX].decode("utf-8", "ignore")
    return path.with_name(f".{base}.{os.getpid()}-{secrets.token_hex(4)}"
                          f"{TEMP_MARK}{suffix}")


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
    """
    check_interrupted()  # nothing is written once a signal has arrived
    path = Path(path)
    _prepare_folder(path.parent)
    tmp = temporary_name(path)
    _LIVE.add(tmp)
    try:
        yield tmp
        if not tmp.exists():
            raise OutputError(f"nothing was written for {path}")
        _fsync_file(tmp)
        with signals_deferred():
            os.replace(tmp, path)
            _LIVE.discard(tmp)
        _fsync_dir(path.parent)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        _remove(tmp)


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


class OutputSet:
    """Files of one run, staged under temporary names and committed together.

    ::

        with OutputSet(out) as outs:
            save_npz(outs.stage("results.npz"), arrays)    # writes the temporary file
            save_json(outs.stage("summary.json"), summary)
        # here both files are in place; after an exception neither was touched

    :meth:`stage` returns the temporary path of a final name; the staged files are renamed
    over their final names in :meth:`commit` (called by ``__exit__`` when the block ends
    without an exception), with SIGINT and SIGTERM deferred so that the set is replaced as a
    whole.  ``stale`` names (e.g. an older run's partial files) are removed at the commit.
    On an exception every staged file is removed and nothing in the folder changes.
    """

    def __init__(self, folder: str | Path, stale: tuple[str, ...] = ()):
        check_interrupted()
        self.folder = Path(folder)
        _prepare_folder(self.folder)
        self.stale = tuple(stale)
        self._staged: dict[Path, Path] = {}
        self.committed = False

    def stage(self, name: str) -> Path:
        """Temporary path standing for ``folder / name`` until the commit."""
        final = self.folder / name
        if final.parent != self.folder:
            raise OutputError(f"{name}: an output set holds plain file names only")
        if final in self._staged:
            return self._staged[final]
        tmp = temporary_name(final)
        self._staged[final] = tmp
        _LIVE.add(tmp)
        return tmp

    def final(self, name: str) -> Path:
        return self.folder / name

    def commit(self) -> dict[str, Path]:
        """Rename every staged file into place (as one step for signals); final paths."""
        check_interrupted()
        missing = [f.name for f, t in self._staged.items() if not t.exists()]
        if missing:
            raise OutputError(f"nothing was written for {', '.join(missing)} in "
                              f"{self.folder}")
        try:
            for tmp in self._staged.values():
                _fsync_file(tmp)
            check_interrupted()
            with signals_deferred():
                for final, tmp in self._staged.items():
                    os.replace(tmp, final)
                    _LIVE.discard(tmp)
                for name in self.stale:
                    if self.folder / name not in self._staged:
                        with contextlib.suppress(FileNotFoundError):
                            (self.folder / name).unlink()
        except OSError as exc:
            self.discard()
            raise OutputError(f"cannot write into {self.folder}: {exc.strerror or exc}"
                              ) from None
        _fsync_dir(self.folder)
        self.committed = True
        return {f.name: f for f in self._staged}

    def discard(self) -> None:
        """Remove every staged temporary file (the folder is left as it was)."""
        for tmp in self._staged.values():
            _remove(tmp)

    def __enter__(self) -> "OutputSet":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None and not self.committed:
                self.commit()
        finally:
            self.discard()
