"""Run ``qm-pin ARGS`` and signal the process at one rename of :mod:`qm_pin.infra.atomic` (a helper
of tests/test_fault_injection.py, run as a program).

    python tests/kill_at_rename.py LOG K WHEN SIGNALS [no-exchange] -- ARGS...

Every call of ``qm_pin.infra.atomic._rename`` (the one place where qm-pin renames an output) is
counted and logged to the JSON file LOG as ``[how, src, dst]``.  At call K (1-based; 0: never)
the process sends itself SIGNALS (``INT``, ``TERM``, ``KILL``, or two at once as
``TERM+TERM``) just ``before`` or ``after`` the rename.  ``no-exchange`` makes the file
system's exchange unavailable, so that the two-rename fall-back runs.  The command runs as
the ``qm-pin`` program does (``qm_pin.cli.main()`` with ``sys.argv``).
"""

from __future__ import annotations

import errno
import json
import os
import signal
import sys


def main() -> None:
    log_path, k, when, signals, *rest = sys.argv[1:]
    split = rest.index("--")
    options, args = rest[:split], rest[split + 1:]
    k = int(k)
    sigs = [getattr(signal, f"SIG{name}") for name in signals.split("+")] if signals else []

    import qm_pin.infra.atomic as atomic

    real_rename, real_renameat2 = atomic._rename, atomic._renameat2
    log: list[list[str]] = []

    def save_log() -> None:
        with open(log_path, "w") as f:
            json.dump(log, f)

    def fire() -> None:
        save_log()
        for s in sigs:
            os.kill(os.getpid(), s)

    def rename(src, dst, how="replace"):
        log.append([how, str(src), str(dst)])
        if len(log) == k and when == "before":
            fire()
        real_rename(src, dst, how)
        if len(log) == k and when == "after":
            fire()

    def no_exchange(src, dst, flags):
        if flags == atomic.RENAME_EXCHANGE:
            raise OSError(errno.EINVAL, os.strerror(errno.EINVAL), str(src))
        return real_renameat2(src, dst, flags)

    atomic._rename = rename
    if "no-exchange" in options:
        atomic._renameat2 = no_exchange
    import atexit

    atexit.register(save_log)
    from qm_pin.cli import main as cli

    sys.argv = ["qm-pin", *args]
    sys.exit(cli())


if __name__ == "__main__":
    main()
