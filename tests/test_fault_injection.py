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

Every output set goes through the one commit of :class:`qm_pin.atomic.OutputSet`: a plain
``pytest`` run kills ``simulate`` (the set with the most files, and its compiler runs) and
``urdf`` (a single file); the other commands carry the ``slow`` mark (``pytest -m slow``, run
by CI).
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
KILLS_PER_COMMAND = 7           # + 2 kills of simulate during a compiler run: 16 in all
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


def _wait_for_background_builds(token: str, bound_s: float = 600.0) -> None:
    """The builds a finished run left to detached processes (qm_pin.infra.compile.Background) are
    done: only then is every later process of the token one that a kill must stop."""
    deadline = time.monotonic() + bound_s
    while _alive(token):
        assert time.monotonic() < deadline, f"background builds still running: {_alive(token)}"
        time.sleep(0.1)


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
    _check_words(rc, signum, text, state, what)
    deadline = time.monotonic() + 5.0  # a killed group may take a moment to be reaped
    while _alive(token) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(token), f"{what}: processes left: {_alive(token)}"
    return state


def _check_words(rc: int, signum: int, text: str, state: str, what: str) -> None:
    """The exit status and the one line say what happened: interrupted before writing (130
    / 143, the old result) or finished (the run's own status 0, the new result), never both."""
    lines = text.strip().splitlines()
    name = signal.Signals(signum).name
    if rc == 128 + signum:
        assert state == "old", f"{what}: {rc} but the new result is in place\n{text}"
        assert lines == [f"qm-pin: interrupted by {name} before writing: earlier results "
                         "untouched"], f"{what}: stderr should be one line:\n{text}"
    elif rc == 0:
        assert state == "new", f"{what}: exit 0 but the old result is in place\n{text}"
        assert lines == [] or (len(lines) == 1 and lines[0].startswith(
            "qm-pin: finished: results written in ")), f"{what}:\n{text}"


def _snapshot(folder: Path, backup: Path) -> None:
    shutil.copytree(folder, backup)


def _restore(backup: Path, folder: Path) -> None:
    """Put the previous good result back (byte copies) for the next kill."""
    shutil.rmtree(folder)
    shutil.copytree(backup, folder)


#: The commands of the two matrices that a plain ``pytest`` run kills (module docstring).
QUICK = ("simulate", "urdf")


def _commands(names) -> list:
    return [name if name in QUICK else pytest.param(name, marks=pytest.mark.slow)
            for name in sorted(names)]


@pytest.mark.parametrize("command", _commands(COMMANDS))
def test_kills_never_corrupt_a_previous_result(command, tmp_path):
    old_args, new_args, names, timing = COMMANDS[command]
    token = uuid.uuid4().hex
    env = _env(tmp_path, token)
    reference, folder, backup = tmp_path / "reference", tmp_path / "out", tmp_path / "old"
    t_new = _run(new_args, reference, env)          # also warms the compile cache
    _run(old_args, folder, env)
    _wait_for_background_builds(token)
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
            pytest.skip("no C compiler run (no C compiler found?)")
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 128 + signum, err.decode()
        assert _check_after_kill(proc, signum, err, folder, names, timing, old, None,
                                 token, f"compile kill {signum.name}") == "old"
        # a build's lock file (qm_pin.infra.cache.build_lock) stays by design: removing a flock'd
        # file races with the next process; it holds no data
        stray = [p.name for p in cache.rglob("*")
                 if p.is_file() and p.suffix not in (".so", ".lock")]
        assert not stray, f"partial files left in the cache: {stray}"
        assert not list(tmpdir.iterdir()), f"left in TMPDIR: {list(tmpdir.iterdir())}"


# ----------------------------------------------------------------------------- every rename
KILLER = REPO / "tests" / "kill_at_rename.py"
#: Kills after renames that precede the commit (staging), per command: a seeded sample.
STAGING_KILLS = 2

#: Each command's output set, killed at every rename: (old arguments, new arguments, the
#: paths the set covers (folders and single files), paths equal in both generations).
#: {out}, {json}, {file}, {npz}, {params} are filled in below; the two generations differ in
#: every file of the set.
SETS = {
    "simulate": (["simulate", "--t-final", "0.25", "--no-progress", "--no-html", "--out",
                  "{out}", "--json", "{json}"],
                 ["simulate", "--t-final", "0.2", "--no-progress", "--no-html", "--out",
                  "{out}", "--json", "{json}"], ("{out}", "{json}"), ()),
    "optimize": (["optimize", "--knots", "8", "--no-html", "--out", "{out}", "--json",
                  "{json}"],
                 ["optimize", "--knots", "6", "--no-html", "--out", "{out}", "--json",
                  "{json}"], ("{out}", "{json}"), ()),
    "mpc": (["mpc", "--target", "0", "0", "-0.2", "--t-final", "0.25", "--step", "euler",
             "--no-html", "--out", "{out}"],
            ["mpc", "--target", "0", "0", "-0.2", "--t-final", "0.2", "--step", "euler",
             "--no-html", "--out", "{out}"], ("{out}",), ()),
    "study": (["study", "robustness", "--runs", "2", "--t-final", "0.2", "--workers", "1",
               "--no-progress", "--no-figures", "--out", "{out}"],
              ["study", "robustness", "--runs", "2", "--t-final", "0.2", "--workers", "1",
               "--no-progress", "--out", "{out}", "--resume"], ("{out}",), ("rows",)),
    "validate": (["validate", "--samples", "12", "--json", "{file}"],
                 ["validate", "--samples", "10", "--json", "{file}"], ("{file}",), ()),
    "view": (["view", "{npz}", "--speed", "2", "--html", "{file}"],
             ["view", "{npz}", "--html", "{file}"], ("{file}",), ()),
    "urdf": (["urdf", "--params", "{params}", "--out", "{file}"], ["urdf", "--out", "{file}"],
             ("{file}",), ()),
}


def _fill(args, where: dict) -> list[str]:
    return [a.format(**where) for a in args]


def _files_of(paths) -> dict[str, bytes]:
    """Every file under ``paths`` (folders walked), by path."""
    out = {}
    for p in map(Path, paths):
        if p.is_dir():
            out.update({str(f): f.read_bytes() for f in sorted(p.rglob("*")) if f.is_file()})
        elif p.exists():
            out[str(p)] = p.read_bytes()
    return out


def _whole(now: dict, old: dict, new_names: set, shared) -> str:
    """'old' (byte for byte), 'new' (the new run's names, each file changed and readable),
    else a description of the mix."""
    if now == old:
        return "old"
    own = {k for k in now if not any(f"/{s}/" in k for s in shared)}
    changed = {k for k in own if old.get(k) != now[k]}
    if set(now) == new_names and changed == own and all(_readable(k) for k in own):
        return "new"
    return f"mixed: unchanged {sorted(own - changed)}, names {sorted(set(now) ^ new_names)}"


def _readable(path: str) -> bool:
    return not str(_content_key(Path(path), ())).startswith("corrupt")


def _leftovers(tmp: Path) -> list[str]:
    """Temporaries or sibling folders of a set anywhere under ``tmp``."""
    from qm_pin.infra.atomic import is_temporary

    return [str(p) for p in tmp.rglob(".*") if is_temporary(p.name) or ".qm-pin-" in p.name]


def _kill_run(args, log: Path, k: int, when: str, signals: str, env, cwd, *options):
    proc = subprocess.Popen([sys.executable, str(KILLER), str(log), str(k), when, signals,
                             *options, "--", *args], env=env, cwd=cwd,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=_default_sigint)
    _, err = proc.communicate(timeout=240)
    return proc.returncode, err.decode("utf-8", "replace")


def _is_commit(entry: list[str]) -> bool:
    """A rename that puts something in its final place (the folder, a single file)."""
    from qm_pin.infra.atomic import is_temporary

    how, _, dst = entry
    return how != "replace" or not (is_temporary(Path(dst).name) or ".qm-pin-" in dst)


@pytest.mark.parametrize("command", _commands(SETS))
def test_a_kill_at_every_rename_leaves_each_set_wholly_old_or_wholly_new(command, tmp_path):
    """SIGINT or SIGTERM at the renames of the output set (after each one from the first
    that commits on, and after a seeded sample of those before it; before the first one
    that commits; two at once there): the set is the old one, byte for byte, with exit
    130 / 143 and 'interrupted before writing', or the whole new one with exit 0 and
    'finished: results written' -- never a mix, never both lines, nothing left behind."""
    old_args, new_args, covers, shared = SETS[command]
    work = tmp_path / "work"
    work.mkdir()
    where = {"out": str(work / "out"), "json": str(work / "report.json"),
             "file": str(work / "result.out"), "npz": str(tmp_path / "motion.npz"),
             "params": str(tmp_path / "heavier.toml")}
    t = np.linspace(0.0, 1.0, 21)
    np.savez(tmp_path / "motion.npz", t=t, q=np.tile([0, 0, 0.5, 0, 0, 0, 1, 0, 0], (21, 1)))
    from qm_pin.model.params import TABLE_II

    TABLE_II.replace(m=0.5).to_toml(tmp_path / "heavier.toml")
    if command in ("view", "urdf"):
        where["file"] = str(work / ("page.html" if command == "view" else "robot.urdf"))
    token = uuid.uuid4().hex
    env = _env(tmp_path, token)
    covers = _fill(covers, where)
    rc, err = _kill_run(_fill(old_args, where), tmp_path / "log.json", 0, "after", "", env,
                        work)
    assert rc == 0, err
    backup = tmp_path / "backup"
    shutil.copytree(work, backup, copy_function=shutil.copy2)
    old = _files_of(covers)

    def restore() -> None:
        shutil.rmtree(work)
        shutil.copytree(backup, work, copy_function=shutil.copy2)

    log = tmp_path / "log.json"
    rc, err = _kill_run(_fill(new_args, where), log, 0, "after", "", env, work)
    assert rc == 0, err
    new_names = set(_files_of(covers))
    renames = json.loads(log.read_text())
    commits = [i + 1 for i, e in enumerate(renames) if _is_commit(e)]
    assert commits, renames
    first = commits[0]
    restore()
    assert _whole(_files_of(covers), old, new_names, shared) == "old"

    rng = random.Random(f"{SEED}-{command}-renames")
    # Every rename from the first commit on; of the renames before it (files put into the
    # hidden sibling folder: the same clean-up whichever it is) a seeded sample.
    staging = rng.sample(range(1, first), min(STAGING_KILLS, first - 1))
    kills = [(k, "after", rng.choice(["INT", "TERM"]))
             for k in sorted(staging) + list(range(first, len(renames) + 1))]
    kills += [(first, "before", rng.choice(["INT", "TERM"])), (first, "before", "TERM+TERM")]
    seen = []
    for k, when, sigs in kills:
        rc, err = _kill_run(_fill(new_args, where), tmp_path / "kill.json", k, when, sigs,
                            env, work)
        what = f"{command}: {sigs} {when} rename {k} of {len(renames)} {renames[k - 1][0]}"
        state = _whole(_files_of(covers), old, new_names, shared)
        expected = "new" if k >= first else "old"  # the commit's renames: signals held
        assert state == expected, f"{what}: {state}\n{err}"
        signum = getattr(signal, f"SIG{sigs.split('+')[0]}")
        assert rc == (0 if expected == "new" else 128 + signum), f"{what}: exit {rc}\n{err}"
        _check_words(rc, signum, err, state, what)
        assert not _leftovers(tmp_path / "work"), f"{what}: {_leftovers(tmp_path / 'work')}"
        seen.append(state)
        if state == "new":
            restore()
    print(f"\n{command}: {len(renames)} renames, first commit {first}: {seen}")
    assert "old" in seen and "new" in seen
    deadline = time.monotonic() + 5.0
    while _alive(token) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(token), _alive(token)


@pytest.mark.parametrize("exchange", [True, False])
def test_sigkill_at_a_commit_rename_is_mended_by_the_next_run(tmp_path, exchange):
    """SIGKILL (no handler, no clean-up) right after each rename of simulate's commit, with
    the file system's exchange and with the two-rename fall-back: after the next set opens
    on the folder (qm_pin.infra.atomic.recover), the folder is wholly old or wholly new."""
    from qm_pin.infra.atomic import recover

    old_args, new_args, covers, _ = SETS["simulate"]
    work = tmp_path / "work"
    work.mkdir()
    where = {"out": str(work / "out"), "json": str(tmp_path / "report.json")}
    env = _env(tmp_path, uuid.uuid4().hex)
    options = () if exchange else ("no-exchange",)
    assert _kill_run(_fill(old_args, where), tmp_path / "log.json", 0, "after", "", env,
                     work)[0] == 0
    old = _files_of([where["out"]])
    backup = tmp_path / "backup"
    shutil.copytree(work, backup)
    log = tmp_path / "log.json"
    assert _kill_run(_fill(new_args, where), log, 0, "after", "", env, work, *options)[0] == 0
    new_names = set(_files_of([where["out"]]))
    renames = json.loads(log.read_text())
    # (without the exchange its attempt is logged too, and fails: the two moves follow)
    folder_renames = [i + 1 for i, e in enumerate(renames)
                      if e[0] == ("exchange" if exchange else "move")]
    assert len(folder_renames) == (1 if exchange else 2), renames
    states = []
    for k in folder_renames:
        shutil.rmtree(work)
        shutil.copytree(backup, work)
        rc, err = _kill_run(_fill(new_args, where), tmp_path / "kill.json", k, "after", "KILL",
                            env, work, *options)
        assert rc == -signal.SIGKILL, err
        recover(where["out"])
        state = _whole(_files_of([where["out"]]), old, new_names, ())
        assert state in ("old", "new"), f"SIGKILL after rename {k}: {state}"
        assert not _leftovers(work), _leftovers(work)
        states.append(state)
    # with the exchange the folder is new at once; moved aside then in, old then new
    assert states == (["new"] if exchange else ["old", "new"]), states
