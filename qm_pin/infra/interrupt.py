"""Clean stops on SIGINT and SIGTERM, and child processes that end with their parent.

:func:`handling_signals` (used by :func:`qm_pin.cli.main`) makes SIGTERM take the same path
as Ctrl-C: the first SIGINT or SIGTERM raises :class:`Interrupted` (a KeyboardInterrupt)
wherever Python is running, so every ``finally`` and ``with`` block on the way out runs
(temporary files removed by :mod:`qm_pin.infra.atomic`, child processes killed by
:func:`run_child`, the viewer's server stopped).  Further signals in the next
``CLEANUP_WINDOW`` seconds are ignored, not raised, so the clean-up finishes.  If a library
swallows the exception and carries on, :func:`check` (called by :mod:`qm_pin.infra.atomic` before
any write) raises it again, so nothing is written after a signal; where Python itself
ignores it (``__del__``, weakref callbacks) it is raised again at the next line.  The CLI then exits
with 128 + the signal number (130 for SIGINT, 143 for SIGTERM) and says that nothing was
written.

Once a run's outputs are committed (:class:`qm_pin.infra.atomic.OutputSet` calls
:func:`note_committed` inside the renames, which run with the signals deferred), a signal no
longer stops the run: the results are complete and what is left is printing; the CLI then
says "finished: results written" and exits with the run's own status.  What a run keeps
when it is stopped part-way (a study's finished rows) is stated with :func:`note_kept`.

:func:`run_child` runs a command (the C compilers of :mod:`qm_pin.infra.compile` and
:mod:`qm_pin.model.pincasadi.build`, the Pinocchio-CasADi generator) in its own process group and
stops the whole group (gcc's cc1, as, ld included) if anything interrupts the wait.
A process registered with :func:`detached` (the background builds of
:class:`qm_pin.infra.compile.Background`) outlives a normal exit, and is stopped the same way when a
signal stops the run.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence

#: Exit status of the CLI after each signal (the shell's 128 + N convention).
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


class Interrupted(KeyboardInterrupt):
    """The run was stopped by a signal (``signum``: SIGINT or SIGTERM)."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


#: The first signal received while :func:`handling_signals` is active (None: none yet).
_received: int | None = None
_received_at = 0.0
#: Outputs committed in this run (folders or files, as the user named them).
_committed: list[str] = []
#: What an interrupted run keeps (None: nothing; the CLI then says "before writing").
_kept: str | None = None
#: The last signal received in the previous :func:`handling_signals` block (time, for the
#: clean-up window during interpreter exit).
_last_signal_at: float | None = None

#: Seconds after the first signal during which further ones are ignored (the
#: clean-up: temporary files, the compiler group's grace time); later ones raise again.
CLEANUP_WINDOW = 5.0


def received() -> int | None:
    """The signal that stopped this run, if one did (SIGINT or SIGTERM number)."""
    return _received


def handled() -> None:
    """The command stopped on the signal as its normal way to end (``qm-pin view``'s live
    server): the CLI then returns the command's own status, not 130 / 143."""
    global _received, _rearmed
    _received, _rearmed = None, False


def note_committed(what: str) -> None:
    """A set of outputs is in place (called inside its renames, signals deferred): from now
    on a signal no longer interrupts the run (:func:`_handler`)."""
    _committed.append(str(what))


def committed() -> list[str]:
    """The outputs committed in this run (empty: nothing written yet)."""
    return list(_committed)


def note_kept(what: str | None) -> None:
    """What the run keeps if it is stopped from now on (``None``: nothing), for the CLI's
    line, e.g. a study's finished rows."""
    global _kept
    _kept = what


def kept() -> str | None:
    return _kept


def check() -> None:
    """Raise :class:`Interrupted` if a signal already arrived in this run.

    A library may swallow the exception raised by the handler (CasADi turns an interrupt
    inside a solver into a solver status, Python ignores exceptions raised in ``__del__``)
    and go on; :mod:`qm_pin.infra.atomic` calls this before it writes or commits anything, so an
    interrupted run never writes results after the signal.
    """
    if _received is not None:
        raise Interrupted(_received)


#: True when an Interrupted was swallowed where Python ignores exceptions: raise it again.
_rearmed = False


def _handler(signum, frame) -> None:
    global _received, _received_at, _rearmed
    now = time.monotonic()
    if _rearmed:
        if _in_hook:      # still inside the hook that rearmed it: raised here, it is lost
            return
        _rearmed = False
        raise Interrupted(_received or signum)
    if _committed:  # the outputs are complete: finish (print), the CLI says so
        if _received is None:
            _received, _received_at = int(signum), now
        return
    if _received is not None and now - _received_at < CLEANUP_WINDOW:
        return  # already stopping: let the clean-up finish
    if _received is None:
        _received, _received_at = int(signum), now
    raise Interrupted(signum)


def _unraisable(hook):
    """``sys.unraisablehook`` that keeps quiet about an Interrupted raised where Python
    ignores exceptions (a ``__del__``, a weakref callback such as the import system's
    module-lock clean-up) and sends the signal again, so that it is raised at the next
    ordinary line instead of being lost (or printed as 'Exception ignored')."""

    def quiet(unraisable) -> None:
        global _rearmed, _in_hook
        if not isinstance(unraisable.exc_value, Interrupted):
            hook(unraisable)
            return
        _in_hook = True
        try:
            _rearmed = True
            # the signal again, from another thread, once this hook has returned: handled
            # inside the hook, its exception would be ignored again (the handler lets a
            # signal that arrives meanwhile pass and the thread sends it again)
            threading.Thread(target=_resend, args=(unraisable.exc_value.signum,),
                             daemon=True).start()
        finally:
            _in_hook = False

    return quiet


#: True while :func:`_unraisable`'s hook runs (a signal handled then would be lost)
_in_hook = False


def _resend(signum: int, period: float = 0.005, attempts: int = 400) -> None:
    """Send ``signum`` again until the handler has raised it outside the hook (or
    :func:`handling_signals` ended meanwhile), at most ``attempts`` times."""
    for _ in range(attempts):
        time.sleep(period)
        if not _rearmed:
            return
        if not _in_hook:
            os.kill(os.getpid(), signum)


@contextlib.contextmanager
def handling_signals(then_default: bool = False) -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` inside the block (main thread only).

    At the end the previous handlers are put back, or with ``then_default`` (a program
    about to exit) the default actions, so that a signal during interpreter exit ends the
    process quietly instead of printing a KeyboardInterrupt traceback.  If a signal already
    arrived in the block, further ones during the exit are ignored for the rest of the
    clean-up window (:func:`_exiting`): a second Ctrl-C or SIGTERM right after the first
    must not kill the process by the default action while it reports and exits.
    """
    global _received, _rearmed, _kept, _last_signal_at
    _received, _rearmed, _kept = None, False, None
    _committed.clear()
    try:
        previous = {s: signal.signal(s, _handler) for s in EXIT_STATUS}
    except ValueError:  # not the main thread: leave the process's handlers alone
        yield
        return
    hook = sys.unraisablehook
    sys.unraisablehook = _unraisable(hook)
    try:
        yield
    finally:
        if _received is not None:
            stop_detached()
        _last_signal_at = _received_at if _received is not None else None
        final = _exiting if _last_signal_at is not None else signal.SIG_DFL
        for s, h in previous.items():
            signal.signal(s, final if then_default else h)
        sys.unraisablehook = hook
        _received, _rearmed, _kept = None, False, None
        _committed.clear()


def _exiting(signum, frame) -> None:
    """Handler during interpreter exit after a signal: ignore further ones in the clean-up
    window, then the default action (a process stuck in its exit can still be stopped)."""
    if _last_signal_at is not None and time.monotonic() - _last_signal_at < CLEANUP_WINDOW:
        return
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM received inside the block take effect when it ends.

    For the few renames that commit a set of outputs (:class:`qm_pin.infra.atomic.OutputSet`):
    inside the block a signal is only recorded (a second one too); at the end the previous
    handlers are put back and the recorded signal is raised again, so it then does what it
    would have done: in the CLI, ``Interrupted`` if nothing was committed in the block, else
    nothing more than being noted (:func:`note_committed`); elsewhere KeyboardInterrupt or
    the default action.
    Python runs signal handlers in the main thread only, whichever thread the signal hit,
    so a recording handler is enough (a thread mask would miss numpy's worker threads).
    Outside the main thread the block runs unprotected.
    """
    got: list[int] = []

    def record(signum, frame) -> None:
        got.append(int(signum))

    try:
        previous = {s: signal.signal(s, record) for s in EXIT_STATUS}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if got:
            signal.raise_signal(got[0])


def exit_status(exc: BaseException | None = None) -> int:
    """128 + the signal that stopped the run (130 for a plain KeyboardInterrupt)."""
    signum = getattr(exc, "signum", None) or _received or signal.SIGINT
    return EXIT_STATUS.get(signum, 128 + int(signum))


#: Detached processes started by this one that may still run (see the module docstring).
_DETACHED: list[subprocess.Popen] = []


def detached(proc: subprocess.Popen) -> None:
    """Register a process started in its own session that outlives a normal exit of this
    one; :func:`handling_signals` stops its group (:func:`_kill_group`) if a signal stops
    the run.  Finished ones are reaped here."""
    _DETACHED[:] = [p for p in _DETACHED if p.poll() is None]
    _DETACHED.append(proc)


def stop_detached() -> None:
    """Stop every registered detached process that still runs (SIGTERM, then SIGKILL)."""
    while _DETACHED:
        proc = _DETACHED.pop()
        if proc.poll() is None:
            _kill_group(proc)


def _group_members(pgid: int) -> list[int]:
    """Processes of group ``pgid`` that can still run (zombies excluded), from /proc; where
    /proc cannot be read, whether a signal still reaches the group."""
    try:
        entries = [e for e in os.listdir("/proc") if e.isdigit()]
    except OSError:
        try:
            os.killpg(pgid, 0)
        except (ProcessLookupError, PermissionError):
            return []
        return [pgid]
    alive = []
    for entry in entries:
        try:
            with open(f"/proc/{entry}/stat", "rb") as fh:
                fields = fh.read().rsplit(b")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if len(fields) > 2 and fields[0] != b"Z" and int(fields[2]) == pgid:
            alive.append(int(entry))
    return alive


def _kill_group(proc: subprocess.Popen, grace: float = 3.0) -> None:
    """SIGTERM to the child's whole group (gcc then deletes its own temporary files), then
    SIGKILL to whatever is left after ``grace`` seconds; returns once the leader is reaped
    and no member of the group runs any more (a linker that outlived its gcc could otherwise
    create its output after the caller removed it)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            if sig == signal.SIGKILL and proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    proc.kill()
        if sig == signal.SIGTERM:
            deadline = time.monotonic() + grace
            try:
                proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                pass
            while _group_members(proc.pid) and time.monotonic() < deadline:
                time.sleep(0.01)
    proc.wait()
    deadline = time.monotonic() + grace
    while _group_members(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.01)


def run_child(cmd: Sequence[str], **kwargs) -> subprocess.CompletedProcess:
    """``subprocess.run(cmd, capture_output=True, text=True)`` in a new process group.

    If the wait is interrupted (KeyboardInterrupt, SIGTERM through :func:`handling_signals`,
    any exception) the whole group gets SIGTERM (then SIGKILL after a grace time) and the
    child is reaped before the exception goes on, so no compiler keeps running or writing
    after qm-pin has stopped.
    """
    kwargs.setdefault("capture_output", True)
    kwargs.setdefault("text", True)
    capture = kwargs.pop("capture_output")
    if capture:
        kwargs.setdefault("stdout", subprocess.PIPE)
        kwargs.setdefault("stderr", subprocess.PIPE)
    with subprocess.Popen(list(cmd), start_new_session=True, **kwargs) as proc:
        try:
            out, err = proc.communicate()
        except BaseException:
            _kill_group(proc)
            raise
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
