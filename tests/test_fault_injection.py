"""Fault injection: `qm-pin simulate` and `qm-pin optimize` killed by SIGINT / SIGTERM at
seeded random moments (start-up, computing, writing) over an --out folder that holds a
previous good result (docs/reliability.md, "Signals and interrupted runs", "Outputs").

After every kill the folder holds either the previous result, unchanged, or the complete
new result of the killed run's options -- file by file and as a set -- and nothing else (no
temporary file, no partial file); the process exited 130 / 143 with one line on stderr (or
died by the signal before qm-pin's handler was installed); no process it started is alive.

The two generations differ (``--t-final 1.2`` vs ``1``, ``--knots 12`` vs ``10``), so a
mix of old and new files is detected.  SVG/PNG are made byte-reproducible with
SOURCE_DATE_EPOCH and ``svg.hashsalt``; the HTML pages carry fresh Meshcat uuids, so a new
page is checked by its length and its last bytes against a reference run.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SEED = 20261216

#: (old options, new options, files of a run, summary keys that hold wall-clock times)
COMMANDS = {
    "simulate": (["simulate", "--t-final", "1.2", "--no-progress"],
                 ["simulate", "--t-final", "1", "--no-progress"],
                 ("results.npz", "summary.json", "fig7.png", "fig7.svg", "results.html"),
                 ("wall_time_s", "real_time_factor")),
    "optimize": (["optimize", "--knots", "12"], ["optimize", "--knots", "10"],
                 ("trajectory.npz", "summary.json", "trajectory.png", "trajectory.html"),
                 ("solve_time_s",)),
}
KILLS_PER_COMMAND = 9           # + 2 kills of simulate during a compiler run: 20 in all
COMPILERS = {"gcc", "cc", "cc1", "as", "ld", "collect2", "x86_64-linux-gnu-gcc"}


def _env(tmp_path: Path, token: str, cache: Path | None = None) -> dict[str, str]:
    rc = tmp_path / "matplotlibrc"
    rc.write_text("svg.hashsalt : qm-pin-fault-injection\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]),
        SOURCE_DATE_EPOCH="0", MATPLOTLIBRC=str(rc), MPLBACKEND="Agg",
        QM_PIN_FAULT_TOKEN=token)
    if cache is not None:
        env["QM_PIN_CACHE_DIR"] = str(cache)
    return env


def _with_tmpdir(env: dict, folder: Path) -> dict:
    """A private TMPDIR (the compile step's generated C sources go there)."""
    folder.mkdir()
    return dict(env, TMPDIR=str(folder))


def _default_sigint() -> None:
    # a background job of a non-interactive shell starts with SIGINT ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(args: list[str], out: Path, env: dict) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "qm_pin.cli", *args, "--out", str(out)],
                            env=env, cwd=out.parent, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, preexec_fn=_default_sigint)


def _run(args: list[str], out: Path, env: dict) -> float:
    t0 = time.perf_counter()
    proc = _start(args, out, env)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err.decode()
    return time.perf_counter() - t0


def _content_key(path: Path, timing: tuple[str, ...]):
    """What must be equal for two files to hold the same result ('corrupt: ...' if the
    file cannot be read)."""
    try:
        return _read_key(path, timing)
    except Exception as exc:  # any failure to read is a corrupt file
        return f"corrupt: {type(exc).__name__}: {exc}"


def _read_key(path: Path, timing: tuple[str, ...]):
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as data:
            h = hashlib.sha256()
            for key in sorted(data.files):
                a = data[key]
                h.update(f"{key}{a.dtype}{a.shape}".encode() + a.tobytes())
            return h.hexdigest()
    if path.suffix == ".json":
        summary = json.loads(path.read_text())
        return json.dumps({k: v for k, v in summary.items() if k not in timing},
                          sort_keys=True)
    data = path.read_bytes()
    if path.suffix == ".html":  # fresh uuids each run: same length and same ending
        return (len(data), data[-400:])
    return hashlib.sha256(data).hexdigest()


def _keys(folder: Path, names, timing) -> dict:
    return {n: _content_key(folder / n, timing) for n in names}


def _alive(token: str) -> list[str]:
    """Live (not zombie) processes whose environment carries ``token``."""
    found = []
    needle = f"QM_PIN_FAULT_TOKEN={token}".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if needle not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        state = stat.rsplit(")", 1)[1].split()[0]
        if state not in ("Z", "X"):
            found.append(f"{entry.name} {stat.split('(', 1)[1].split(')', 1)[0]} {state}")
    return found


def _compiler_running(token: str) -> bool:
    return any(p.split()[1] in COMPILERS for p in _alive(token))


def _check_after_kill(proc, signum, err: bytes, folder: Path, names, timing, old, new,
                      token: str, what: str) -> str:
    """All the promises after one kill; returns 'old' or 'new' (what the folder holds)."""
    text = err.decode("utf-8", "replace")
    rc = proc.returncode
    assert rc in (128 + signum, -signum, 0), f"{what}: exit status {rc}\n{text}"
    left = sorted(p.name for p in folder.iterdir())
    assert left == sorted(names), f"{what}: folder holds {left}"
    keys = _keys(folder, names, timing)
    state = "old" if keys == old else "new" if keys == new else None
    mixed = {n: ("old" if keys[n] == old[n] else "new" if keys[n] == new[n] else "corrupt")
             for n in names}
    assert state is not None, f"{what}: not one complete result: {mixed}"
    startup = rc == -signum and state == "old"  # before qm-pin's handler was installed
    if not startup:  # (there Python's own KeyboardInterrupt traceback may show)
        assert "Traceback" not in text and "Exception ignored" not in text, \
            f"{what}:\n{text}"
    if rc == 128 + signum:
        lines = text.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("qm-pin: interrupted"), \
            f"{what}: stderr should be one line:\n{text}"
    deadline = time.monotonic() + 5.0  # a killed group may take a moment to be reaped
    while _alive(token) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(token), f"{what}: processes left: {_alive(token)}"
    return state


def _snapshot(folder: Path, backup: Path) -> None:
    shutil.copytree(folder, backup)


def _restore(backup: Path, folder: Path) -> None:
    """Put the previous good result back (byte copies) for the next kill."""
    shutil.rmtree(folder)
    shutil.copytree(backup, folder)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_kills_never_corrupt_a_previous_result(command, tmp_path):
    old_args, new_args, names, timing = COMMANDS[command]
    token = uuid.uuid4().hex
    env = _env(tmp_path, token)
    reference, folder, backup = tmp_path / "reference", tmp_path / "out", tmp_path / "old"
    t_new = _run(new_args, reference, env)          # also warms the compile cache
    _run(old_args, folder, env)
    _snapshot(folder, backup)
    new, old = _keys(reference, names, timing), _keys(folder, names, timing)
    assert all(old[n] != new[n] for n in names), "the two generations must differ"

    rng = random.Random(f"{SEED}-{command}")
    # stratified over the whole run (start-up, computing, writing): kill i at a random
    # moment of the i-th of K equal slices of the run's duration
    strata = list(range(KILLS_PER_COMMAND))
    rng.shuffle(strata)
    sigs = [signal.SIGINT, signal.SIGTERM] * (KILLS_PER_COMMAND // 2 + 1)
    rng.shuffle(sigs)
    t_run = t_new
    delivered, handled, states, log, attempt = 0, 0, [], [], 0
    for stratum, signum in zip(strata, sigs):
        for _ in range(6):  # the machine's load varies: a run that ended first is retried
            attempt += 1
            delay = t_run * (stratum + rng.random()) / KILLS_PER_COMMAND
            tmpdir = tmp_path / f"tmp-{attempt}"
            t0 = time.perf_counter()
            proc = _start(new_args, folder, _with_tmpdir(env, tmpdir))
            time.sleep(delay)
            sent = proc.poll() is None
            if sent:
                proc.send_signal(signum)
            try:
                _, err = proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
                pytest.fail(f"{command} did not stop within 60 s of {signum.name}")
            what = f"{command} kill {attempt} ({signum.name} at {delay:.2f} s)"
            state = _check_after_kill(proc, signum, err, folder, names, timing, old, new,
                                      token, what)
            assert not list(tmpdir.iterdir()), f"{what}: left in TMPDIR: {list(tmpdir.iterdir())}"
            if state == "new":  # start the next kill from the old result again
                _restore(backup, folder)
            if sent:
                break
            # it finished before the kill: aim earlier (runs vary with the machine's load)
            t_run = 0.85 * min(t_run, time.perf_counter() - t0)
        assert sent, f"{command} always finished before kill {stratum}"
        delivered += 1
        states.append(state)
        handled += proc.returncode == 128 + signum
        log.append(f"{signum.name}@{delay:.2f}s:{proc.returncode}:{state}")
    print(f"\n{command}: {delivered} kills delivered over 0..{t_new:.1f} s, {handled} "
          f"through the handler; folder afterwards: {states.count('old')} old, "
          f"{states.count('new')} new\n  " + " ".join(sorted(log, key=lambda x: float(
              x.split("@")[1].split("s")[0]))))
    # the handler's path, not the default action, is what most kills exercised
    assert delivered == KILLS_PER_COMMAND and handled >= delivered // 2, (delivered, handled)
    if command == "simulate":
        _kill_during_compiler_runs(tmp_path, folder, backup, new_args, names, timing, old)


def _kill_during_compiler_runs(tmp_path, folder, backup, args, names, timing, old) -> None:
    """An empty compile cache: the signal arrives while gcc builds the closed loop; no
    compiler survives, no partial library stays in the cache, the old result stays."""
    _restore(backup, folder)
    for signum in (signal.SIGTERM, signal.SIGINT):
        token = uuid.uuid4().hex
        cache = tmp_path / f"cache-{signum.name}"
        tmpdir = tmp_path / f"tmp-{signum.name}"
        proc = _start(args, folder, _with_tmpdir(_env(tmp_path, token, cache), tmpdir))
        deadline = time.monotonic() + 120
        while not _compiler_running(token) and proc.poll() is None:
            assert time.monotonic() < deadline, "no compiler started"
            time.sleep(0.005)
        if proc.poll() is not None:
            pytest.skip("no C compiler run (no compiler on this machine?)")
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 128 + signum, err.decode()
        assert _check_after_kill(proc, signum, err, folder, names, timing, old, None,
                                 token, f"compile kill {signum.name}") == "old"
        # a build's lock file (qm_pin.cache.build_lock) stays by design: removing a flock'd
        # file races with the next process; it holds no data
        stray = [p.name for p in cache.rglob("*")
                 if p.is_file() and p.suffix not in (".so", ".lock")]
        assert not stray, f"partial files left in the cache: {stray}"
        assert not list(tmpdir.iterdir()), f"left in TMPDIR: {list(tmpdir.iterdir())}"
