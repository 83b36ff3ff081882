"""One validation layer for the boundary of every public function and every command.

Each check takes the *name* of the field as the user knows it (``--dt`` on the command
line, ``dt`` in the API), the value, and the allowed range; it returns the value in its
canonical type or raises one line naming the field and the range:
:class:`qm_pin.infra.errors.InputTypeError` (a ``TypeError``) for a wrong type,
:class:`qm_pin.infra.errors.InputError` (a ``ValueError``) for a value out of range.  The command
line prints that line and exits with status 2 (``docs/reliability.md``, "Bad input").

Ceilings (refused up front, before any work): :func:`check_memory` refuses a run that would
allocate more than :data:`MEMORY_FRACTION` of the memory available now, and says how much it
would need; the step and size ceilings of each command are stated beside its options.
"""

from __future__ import annotations

import argparse
import math
import numbers
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from .errors import InputError, InputTypeError, QmPinError

#: A run may allocate at most this fraction of the memory available when it starts.
MEMORY_FRACTION = 0.5
#: Ceilings of an optimal control problem (ocp.Problem, for every vehicle): steps N,
#: horizon T (s), magnitude of positions and heights (m), of forces (N) and torques (N m)
#: it may name.
MAX_KNOTS = 1000
MAX_HORIZON = 100.0
MAX_LENGTH = 1e3
MAX_FORCE = 1e3


# ----------------------------------------------------------------------------- scalars
def _g(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e7 else f"{x:g}"


def _range_text(lo, hi, lo_open: bool, hi_open: bool, unit: str) -> str:
    """'>= 1 and <= 1000', '> 0 s', ...: the allowed range, as the error messages say it."""
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {_g(lo)}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {_g(hi)}")
    text = " and ".join(parts) if parts else "finite"
    return f"{text} {unit}" if unit else text


def number(name: str, value: Any, lo: float | None = None, hi: float | None = None, *,
           lo_open: bool = False, hi_open: bool = False, unit: str = "") -> float:
    """``value`` as a finite float within [lo, hi] (open ends with ``lo_open``/``hi_open``)."""
    rng = _range_text(lo, hi, lo_open, hi_open, unit)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InputTypeError(f"{name} must be a number {rng}, got {value!r}")
    try:
        x = float(value)
    except OverflowError:  # an int beyond the double range
        raise InputError(f"{name} must be a number {rng}, got {value!r}") from None
    bad = not math.isfinite(x)
    if lo is not None:
        bad |= x <= lo if lo_open else x < lo
    if hi is not None:
        bad |= x >= hi if hi_open else x > hi
    if bad:
        shown = value if type(value) in (int, float) else x  # not 'np.float64(...)'
        raise InputError(f"{name} must be {rng}, got {shown!r}")
    return x


def integer(name: str, value: Any, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int within [lo, hi]; refuses bools and non-integral numbers (2.5)."""
    rng = _range_text(lo, hi, False, False, "")
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise InputTypeError(f"{name} must be an integer {rng}, got {value!r}")
    n = int(value)
    if (lo is not None and n < lo) or (hi is not None and n > hi):
        raise InputError(f"{name} must be {rng}, got {n}")
    return n


def flag(name: str, value: Any) -> bool:
    """``value`` as a bool (True/False only)."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputTypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def choice(name: str, value: Any, allowed: Iterable[str]) -> str:
    """``value`` if it is one of ``allowed``."""
    allowed = tuple(allowed)
    if not isinstance(value, str) or value not in allowed:
        raise InputError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    return value


def instance(name: str, value: Any, cls: type, what: str | None = None) -> Any:
    """``value`` if it is a ``cls``."""
    if not isinstance(value, cls):
        raise InputTypeError(f"{name} must be {what or 'a ' + cls.__name__}, got "
                             f"{type(value).__name__} {_short(value)}")
    return value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


# ----------------------------------------------------------------------------- arrays
def _is_symbolic(value: Any) -> bool:
    return type(value).__module__.split(".")[0] == "casadi"


def vector(name: str, value: Any, size: int, *, symbolic: bool = False) -> Any:
    """A length-``size`` vector of finite floats (numpy array); with ``symbolic`` a CasADi
    expression of ``size`` entries is also accepted and returned unchanged."""
    if symbolic and _is_symbolic(value):
        if value.numel() != size:
            raise InputError(f"{name} must have {size} entries, got a {value.shape} "
                             "expression")
        return value
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None and symbolic and isinstance(value, (list, tuple, np.ndarray)) and any(
            _is_symbolic(x) for x in np.ravel(np.asarray(value, dtype=object))):
        if np.size(np.asarray(value, dtype=object)) != size:
            raise InputError(f"{name} must have {size} entries, got "
                             f"{np.size(np.asarray(value, dtype=object))}")
        return value
    if a is None:
        raise InputTypeError(f"{name} must be {size} numbers, got {_short(value)}")
    if a.ndim == 2 and 1 in a.shape:
        a = a.ravel()
    if a.shape != (size,):
        raise InputError(f"{name} must be {size} numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be finite, got {a.tolist()}")
    return a


# ----------------------------------------------------------------------------- ceilings
def available_memory() -> int:
    """Bytes available now (MemAvailable of /proc/meminfo, else free pages by sysconf)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 2 ** 62


def format_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} EiB"  # pragma: no cover


def check_memory(what: str, nbytes: float, fraction: float = MEMORY_FRACTION) -> None:
    """Refuse a run that would allocate more than ``fraction`` of the available memory."""
    avail = available_memory()
    if nbytes > fraction * avail:
        raise InputError(f"{what} would need about {format_bytes(nbytes)} of memory; the "
                         f"ceiling is {fraction:g} of the {format_bytes(avail)} available "
                         "now: ask for less")


def check_steps(what: str, n: float, ceiling: int) -> int:
    """Refuse a run of more than ``ceiling`` steps (a run that would take hours or days)."""
    if not math.isfinite(n) or n > ceiling:
        raise InputError(f"{what} would take {n:.3g} steps; the ceiling is {ceiling:.3g}")
    return int(n)


# ----------------------------------------------------------------------------- network
def host(name: str, value: Any) -> str:
    """A host name or address that resolves (``999.1.1.1`` made the viewer's server hang)."""
    import socket

    if not isinstance(value, str) or not value or len(value) > 253:
        raise InputError(f"{name} must be a host name or IP address, got {value!r}")
    try:
        socket.getaddrinfo(value, None)
    except (socket.gaierror, UnicodeError, ValueError):
        raise InputError(f"{name}: '{value}' is not a valid host name or IP address "
                         f"(it does not resolve)") from None
    return value


# ----------------------------------------------------------------------------- paths
def _name_max(folder: Path) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        return 255


def _existing_parent(path: Path) -> Path:
    parent = path.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    return parent


def _check_names(name: str, path: Path) -> None:
    text = str(path)
    if not text or "\0" in text:
        raise InputError(f"{name}: {text!r} is not a usable path")
    if len(os.fsencode(text)) > 4000:
        raise InputError(f"{name}: path of {len(text)} characters is too long")
    parent = _existing_parent(path)
    limit = _name_max(parent)
    for part in path.parts:
        if len(os.fsencode(part)) > limit:
            raise InputError(f"{name}: the name '{part[:20]}...' has {len(part)} characters; "
                             f"this file system allows at most {limit}")


def _probe_write(name: str, folder: Path, target: Path) -> None:
    """Create and remove a temporary file in ``folder`` (os.access is blind for root and
    for read-only mounts)."""
    try:
        with tempfile.TemporaryFile(dir=folder, prefix=".qm-pin-probe-"):
            pass
    except OSError as exc:
        raise InputError(f"{name}: cannot write {target}: {folder} is not writable "
                         f"({exc.strerror})") from None


def _check_writable_parent(name: str, path: Path) -> None:
    parent = _existing_parent(path)
    if not parent.is_dir():
        raise InputError(f"{name}: {parent} is not a folder, cannot create {path} in it")
    _probe_write(name, parent, path)


def output_dir(name: str, path: Any) -> Path:
    """An output folder that exists or can be created: not a file, writable, short names."""
    path = _path(name, path)
    _check_names(name, path)
    if path.exists():
        if not path.is_dir():
            raise InputError(f"{name}: {path} exists and is not a folder")
        _probe_write(name, path, path)
    else:
        _check_writable_parent(name, path)
    return path


def output_file(name: str, path: Any) -> Path:
    """An output file that can be written: not a folder, its folder writable, short names."""
    path = _path(name, path)
    _check_names(name, path)
    if path.is_dir() or str(path).endswith(os.sep):
        raise InputError(f"{name}: {path} is a folder; give a file name")
    if path.exists() and not path.is_file():
        raise InputError(f"{name}: {path} exists and is not a regular file")
    _check_writable_parent(name, path)
    return path


def read_text(path: Any, what: str, error: type[QmPinError] = InputError,
              max_bytes: int = 64 * 2 ** 20) -> str:
    """The UTF-8 text of a small text file; ``error`` (one line) for a missing, unreadable,
    binary, non-UTF-8 or oversized file.  ``what`` names the file ("parameter file")."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if path.is_dir():
            raise error(f"cannot read {what} {path}: it is a folder")
        if not path.is_file():  # /dev/zero, a FIFO: reading would never end
            raise error(f"cannot read {what} {path}: not a regular file")
        if size > max_bytes:
            raise error(f"{what} {path} is {format_bytes(size)}; a text file of at most "
                        f"{format_bytes(max_bytes)} is expected")
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror}") from None
    if b"\0" in data:
        raise error(f"{what} {path} is a binary file, not UTF-8 text")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {path} is not UTF-8 text (byte {exc.start})") from None


def read_npz(path: Any, what: str, error: type[QmPinError] = InputError,
             numeric: Iterable[str] = ()) -> dict[str, np.ndarray]:
    """All arrays of a NumPy ``.npz`` file given by the user; ``error`` (one line) for a
    missing file, a folder or special file, a single ``.npy`` array, a pickle or any other
    format, a damaged or truncated archive, arrays that need pickle, or a ``numeric`` key
    whose array is not numbers.  ``what`` names the file ("results file")."""
    import zipfile
    import zlib

    path = Path(path)
    if not path.exists():
        raise error(f"{what} {path} not found")
    if not path.is_file():
        raise error(f"cannot read {what} {path}: "
                    f"{'it is a folder' if path.is_dir() else 'not a regular file'}")
    failures = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error)
    try:
        with open(path, "rb") as fh:
            head = fh.read(6)
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror}") from None
    if head == b"\x93NUMPY":  # a .npy file loads as one array
        raise error(f"{path} is a single .npy array, not an .npz {what} of named arrays")
    if not head.startswith(b"PK"):
        raise error(f"{path} is not a readable NumPy .npz {what} (not a zip archive: a "
                    "JSON, text or pickle file?)")
    try:
        data = np.load(path, allow_pickle=False)
    except failures as exc:
        raise error(f"{path} is not a readable NumPy .npz {what} ({_first_line(exc)})"
                    ) from None
    if not isinstance(data, np.lib.npyio.NpzFile):  # a .npy file loads as one array
        raise error(f"{path} is a single .npy array, not an .npz {what} of named arrays")
    try:
        with data:
            arrays = {key: data[key] for key in data.files}
    except failures as exc:
        raise error(f"{path} is not a readable NumPy .npz {what} ({_first_line(exc)})"
                    ) from None
    for key in numeric:
        if key in arrays and not (np.issubdtype(arrays[key].dtype, np.number)
                                  or arrays[key].dtype == bool):
            raise error(f"{path}: array '{key}' is not numeric ({arrays[key].dtype})")
    return arrays


def _first_line(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _path(name: str, value: Any) -> Path:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (str, os.PathLike)):
        raise InputTypeError(f"{name} must be a path, got {_short(value)}")
    return Path(value)


def as_option(exc: InputError, names: dict[str, str] | None = None) -> InputError:
    """The same error naming the command-line option (``dt must ...`` -> ``--dt must ...``)
    when the message starts with an API field name; ``names`` maps the fields whose option
    is spelled otherwise (``{"horizon": "--prediction-horizon"}``)."""
    text = str(exc)
    head, sep, rest = text.partition(" ")
    if sep and head.isidentifier() and rest.startswith(("must", "would")):
        option = (names or {}).get(head, f"--{head.replace('_', '-')}")
        text = f"{option} {rest}"
    return type(exc)(text)


# ----------------------------------------------------------------------------- argparse
def _parse_float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None


def _parse_int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        pass
    x = _parse_float(text)  # '1e9' is an integer written as a float: range-checked below
    if not (math.isfinite(x) and x == int(x)):
        raise argparse.ArgumentTypeError(f"'{text}' is not an integer")
    return int(x)


def arg_float(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
              hi_open: bool = False, unit: str = "") -> Callable[[str], float]:
    """An argparse ``type=``: a finite float within the range (argparse names the option)."""
    def parse(text: str) -> float:
        x = _parse_float(text)
        try:
            return number("value", x, lo, hi, lo_open=lo_open, hi_open=hi_open, unit=unit)
        except InputError:
            raise argparse.ArgumentTypeError(
                f"must be {_range_text(lo, hi, lo_open, hi_open, unit)}, got '{text}'") from None
    parse.__name__ = "number"
    return parse


def arg_int(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An argparse ``type=``: an integer within [lo, hi]."""
    def parse(text: str) -> int:
        n = _parse_int(text)
        try:
            return integer("value", n, lo, hi)
        except InputError:
            raise argparse.ArgumentTypeError(
                f"must be an integer {_range_text(lo, hi, False, False, '')}, got '{text}'"
            ) from None
    parse.__name__ = "integer"
    return parse
