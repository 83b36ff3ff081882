"""qm_pin.infra.atomic and qm_pin.infra.interrupt: atomic files, output sets, deferred signals,
child process groups, the CLI's exit status on SIGTERM (docs/reliability.md)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from qm_pin.infra.atomic import (OutputError, OutputSet, atomic_path, is_temporary,
                                 live_temporaries, save_json, save_npz, write_text)
from qm_pin.infra.interrupt import Interrupted, handling_signals, run_child, signals_deferred

REPO = Path(__file__).resolve().parents[1]


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_write_replaces_the_whole_file_and_leaves_no_temporary(tmp_path):
    path = write_text(tmp_path / "a.txt", "old")
    write_text(path, "new content")
    assert path.read_text() == "new content"
    assert _files(tmp_path) == ["a.txt"] and not live_temporaries()


def test_an_exception_while_writing_keeps_the_previous_file(tmp_path):
    path = save_npz(tmp_path / "r.npz", {"t": np.arange(3.0)})

    class Boom(Exception):
        pass

    def bad_arrays():
        for k in range(5):
            yield f"a{k}", np.zeros(1000)
        raise Boom  # half-way through the archive

    with pytest.raises(Boom):
        with atomic_path(path) as tmp:
            assert is_temporary(tmp) and tmp.parent == tmp_path and tmp.suffix == ".npz"
            np.savez(tmp, **dict(bad_arrays()))
    with np.load(path) as data:
        assert list(data.files) == ["t"] and np.array_equal(data["t"], [0, 1, 2])
    assert _files(tmp_path) == ["r.npz"] and not live_temporaries()


def test_keyboard_interrupt_inside_a_write_removes_the_temporary(tmp_path):
    path = write_text(tmp_path / "s.json", "{}")
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(path) as tmp:
            tmp.write_text('{"half')
            raise KeyboardInterrupt
    assert path.read_text() == "{}" and _files(tmp_path) == ["s.json"]


def test_a_long_final_name_gets_a_temporary_name_the_file_system_takes(tmp_path):
    name = "r" * 240 + ".npz"   # 244 bytes: a valid name; name + pid + token would not be
    save_npz(tmp_path / name, {"t": np.zeros(1)})
    assert _files(tmp_path) == [name]


def test_output_set_commits_all_or_nothing(tmp_path):
    with OutputSet(tmp_path) as outs:
        save_json(outs.stage("summary.json"), {"run": 1})
        save_npz(outs.stage("results.npz"), {"t": np.zeros(2)})
        assert _files(tmp_path) == []  # written aside: nothing shows before the commit
    assert _files(tmp_path) == ["results.npz", "summary.json"]
    with pytest.raises(RuntimeError):
        with OutputSet(tmp_path) as outs:
            save_json(outs.stage("summary.json"), {"run": 2})
            raise RuntimeError("solver crashed before results.npz")
    assert json.loads((tmp_path / "summary.json").read_text()) == {"run": 1}
    assert _files(tmp_path) == ["results.npz", "summary.json"]


def test_output_set_removes_stale_names_only_at_the_commit(tmp_path):
    write_text(tmp_path / "results.partial.npz", "x")
    write_text(tmp_path / "keep.txt", "x")
    with OutputSet(tmp_path, stale=("results.partial.npz",)) as outs:
        write_text(outs.stage("results.npz"), "good")
        assert (tmp_path / "results.partial.npz").exists()
    assert _files(tmp_path) == ["keep.txt", "results.npz"]


def test_a_name_that_cannot_be_a_folder_is_one_clear_error(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="a file of that name exists"):
        write_text(tmp_path / "file" / "a.txt", "x")
    with pytest.raises(OutputError, match="file"):
        OutputSet(tmp_path / "file")


def test_a_signal_during_the_commit_takes_effect_after_it():
    done = []
    with pytest.raises(KeyboardInterrupt):
        with signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
            done.append("renames finished")
    assert done == ["renames finished"]


def test_sigterm_becomes_interrupted_and_the_handlers_are_restored():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Interrupted) as info:
        with handling_signals():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
    assert info.value.signum == signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) == before


def _alive(token: str) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and f"RELIO_TOKEN={token}".encode() in \
                    (entry / "environ").read_bytes().split(b"\0"):
                if (entry / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
                    pids.append(int(entry.name))
        except OSError:
            pass
    return pids


def test_an_interrupted_child_dies_with_its_own_children():
    """run_child kills the whole process group (gcc's cc1 and as too)."""
    token = uuid.uuid4().hex
    env = dict(os.environ, RELIO_TOKEN=token)

    def alarm(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, alarm)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.5)
        with pytest.raises(KeyboardInterrupt):
            run_child(["sh", "-c", "sleep 30 & sleep 30; wait"], env=env)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    deadline = time.monotonic() + 5
    while _alive(token) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(token)
    res = run_child(["sh", "-c", "echo out; echo err >&2; exit 3"])
    assert (res.returncode, res.stdout, res.stderr) == (3, "out\n", "err\n")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_cli_exits_143_or_130_with_one_line(tmp_path, signum):
    """`qm-pin validate` with many samples, stopped mid-computation: its --json not written."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-m", "qm_pin.cli", "validate", "--samples", "100000", "--json",
         str(tmp_path / "v.json")], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(4.0)
    assert proc.poll() is None, proc.stderr.read().decode()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    lines = err.decode().strip().splitlines()
    assert proc.returncode == 128 + signum, err.decode()
    assert lines == [f"qm-pin: interrupted by {signal.Signals(signum).name} before writing: "
                     "earlier results untouched"]
    assert _files(tmp_path) == []


def test_a_diverged_simulation_keeps_the_previous_good_result(tmp_path):
    from qm_pin.model.params import PID, TABLE_III
    from qm_pin.sim import SimConfig, save_results, simulate

    good = simulate(SimConfig(controller="exact", t_final=0.2, duration=2.0))
    save_results(good, tmp_path, html=False)
    before = (tmp_path / "results.npz").read_bytes()
    bad = simulate(SimConfig(controller="exact", gains=TABLE_III.__class__(
        phi=PID(-64.0, -16.0, 0.0)), t_final=5.0, duration=1.0, chunk=100))
    assert bad.summary["status"].startswith("diverged")
    paths = save_results(bad, tmp_path, html=False)
    assert (tmp_path / "results.npz").read_bytes() == before
    assert paths["results"].name == "results.partial.npz"
    partial = json.loads((tmp_path / "summary.partial.json").read_text())
    assert partial["status"] == "failed" and partial["failure"].startswith("diverged")
    with np.load(paths["results"]) as data:
        assert 0 < len(data["t"]) < 5000
    save_results(good, tmp_path, html=False)  # a complete run: the stale partial files go
    assert _files(tmp_path) == ["fig7.png", "fig7.svg", "results.npz", "summary.json"]


def test_a_failed_optimisation_keeps_the_previous_optimum(tmp_path):
    from ocp import OcpError, canonical
    from ocp.run import optimize

    optimize(canonical(knots=10), "gn", tmp_path, html=False)
    before = {n: (tmp_path / n).read_bytes() for n in _files(tmp_path)}
    assert sorted(before) == ["summary.json", "trajectory.npz", "trajectory.png"]
    # 40 m: inside the workspace bound (50.0 m in 2 s), so the solver runs and fails
    with pytest.raises(OcpError, match="trajectory.partial.npz"):
        optimize(canonical(knots=10, target=(40.0, 0.0, 0.0)), "gn", tmp_path, html=False)
    assert {n: (tmp_path / n).read_bytes() for n in before} == before
    partial = json.loads((tmp_path / "summary.partial.json").read_text())
    assert partial["status"] == "failed" and partial["solver_status"]


def test_view_stops_on_sigterm_and_its_server_ends(tmp_path):
    """`qm-pin view` (live) is stopped by SIGTERM like by Ctrl-C: exit 0, server gone."""
    token = uuid.uuid4().hex
    env = dict(os.environ, PYTHONPATH=str(REPO), RELIO_TOKEN=token)
    proc = subprocess.Popen([sys.executable, "-m", "qm_pin.cli", "view"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("viewer at http://127.0.0.1:"), line + proc.stderr.read()
        assert len(_alive(token)) >= 2  # qm-pin and its Meshcat server
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0 and "viewer stopped" in out and "Traceback" not in err, err
    deadline = time.monotonic() + 5
    while _alive(token) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(token)


def test_an_interrupt_swallowed_by_a_library_still_stops_the_writes(tmp_path, monkeypatch,
                                                                     capsys):
    """CasADi turns an interrupt inside a solver into a status and goes on: qm-pin must
    still write nothing after the signal and exit 143."""
    import qm_pin.validation.hand_model
    from qm_pin.cli import main

    def swallowing_run(samples, seed, params):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)
        except KeyboardInterrupt:
            pass  # what a library that catches everything does
        return {"passed": True}

    monkeypatch.setattr(qm_pin.validation.hand_model, "run", swallowing_run)
    monkeypatch.setattr(qm_pin.validation.hand_model, "format_report", lambda report: "report")
    assert main(["validate", "--json", str(tmp_path / "v.json")]) == 143
    assert _files(tmp_path) == []
    assert capsys.readouterr().err.startswith("qm-pin: interrupted by SIGTERM")
    write_text(tmp_path / "after.txt", "the API writes again once main has returned")


def test_an_interrupt_raised_where_python_ignores_exceptions_is_raised_again(capsys):
    """A signal handled inside a __del__ (or the import system's weakref callbacks) must
    neither be lost nor printed as 'Exception ignored ... Traceback'."""

    class Slow:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.2)  # the handler runs here, inside __del__

    reached = []
    with pytest.raises(Interrupted):
        with handling_signals():
            obj = Slow()
            del obj
            reached.append("after __del__")
            time.sleep(1.0)
            reached.append("not reached")
    assert reached == ["after __del__"]
    assert "Exception ignored" not in capsys.readouterr().err


def test_a_signal_after_the_command_has_finished_ends_the_program_quietly(tmp_path):
    """Between main() returning and the interpreter's exit: the default action, no
    KeyboardInterrupt traceback; the command's output is complete."""
    code = ("import os, signal, sys, time; from qm_pin.cli import main; "
            f"sys.argv = ['qm-pin', 'urdf', '--out', {str(tmp_path / 'r.urdf')!r}]; "
            "main(); os.kill(os.getpid(), signal.SIGINT); time.sleep(5); sys.exit(7)")
    res = subprocess.run([sys.executable, "-c", code], env=dict(os.environ,
                         PYTHONPATH=str(REPO)), capture_output=True, text=True, timeout=60,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert res.returncode == -signal.SIGINT and "Traceback" not in res.stderr, res.stderr
    assert (tmp_path / "r.urdf").read_text().rstrip().endswith("</robot>")


# ----------------------------------------------------------------------------- whole sets
def _state(folder: Path, sets: dict[str, dict[str, str]]) -> str:
    """Which of ``sets`` (name -> {file: text}) the folder holds, exactly; else 'mixed'."""
    if not folder.is_dir():
        return "missing"
    here = {p.name: p.read_text() for p in folder.iterdir() if p.is_file()}
    return next((k for k, v in sets.items() if v == here), f"mixed: {here}")


def test_a_set_replaces_the_folder_at_one_rename(tmp_path, monkeypatch):
    """Read at every rename of the commit (before and after it): the folder always holds the
    whole old set or the whole new one, and a single rename turns it from old to new."""
    import qm_pin.infra.atomic as atomic

    out = tmp_path / "out"
    old = {"summary.json": "old summary", "results.npz": "old results", "fig.png": "old fig"}
    new = {"summary.json": "new summary", "results.npz": "new results", "fig.png": "new fig"}
    with OutputSet(out) as outs:
        for name, text in old.items():
            write_text(outs.stage(name), text)
    seen = []
    real = atomic._rename

    def spy(src, dst, how="replace"):
        seen.append(_state(out, {"old": old, "new": new}))
        real(src, dst, how)
        seen.append(_state(out, {"old": old, "new": new}))

    monkeypatch.setattr(atomic, "_rename", spy)
    with OutputSet(out) as outs:
        for name, text in new.items():
            write_text(outs.stage(name), text)
    assert len(seen) == 2 * (len(new) + 1)   # one per file (aside) + the folder's exchange
    assert set(seen) == {"old", "new"}, seen
    assert seen.index("new") == len(seen) - 1  # only the last rename shows the new set
    assert not [p for p in tmp_path.iterdir() if p.name != "out"]  # no sibling left


def test_the_entries_a_set_does_not_write_are_kept_as_they_were(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "data").mkdir()
    (out / "data" / "raw.csv").write_text("1,2")
    (out / "results.partial.npz").write_text("an older failed run")
    (out / ".summary.json.999999-0123abcd.tmp.json").write_text("a killed writer's")
    inode = (out / "notes.txt").stat().st_ino
    with OutputSet(out, stale=("results.partial.npz",)) as outs:
        write_text(outs.stage("results.npz"), "good")
    assert _files(out) == ["data", "notes.txt", "results.npz"]
    assert (out / "notes.txt").stat().st_ino == inode  # the same file, not a copy
    assert (out / "data" / "raw.csv").read_text() == "1,2"


def test_nested_sets_and_extra_files_commit_with_the_outer_set(tmp_path):
    out, report = tmp_path / "out", tmp_path / "report.json"
    write_text(out / "summary.json", "old")
    write_text(report, "old report")
    for fail in (True, False):
        with pytest.raises(RuntimeError) if fail else contextlib.nullcontext():
            with OutputSet(out, files=(report,)) as outs:
                write_text(outs.stage("summary.json"), "new")
                with OutputSet(out / "track") as track:
                    write_text(track.stage("tracking.json"), "track")
                write_text(out / "routed.txt", "a plain write into the folder joins the set")
                write_text(report, "new report")
                assert (out / "summary.json").read_text() == "old" and \
                    report.read_text() == "old report"
                if fail:
                    raise RuntimeError("a bug after everything was written")
        if fail:
            assert _files(out) == ["summary.json"] and report.read_text() == "old report"
    assert _files(out) == ["routed.txt", "summary.json", "track"]
    assert (out / "track" / "tracking.json").read_text() == "track"
    assert report.read_text() == "new report"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "report.json"]
    assert not live_temporaries()


def test_a_failed_run_commits_what_it_wrote_before_raising(tmp_path):
    from qm_pin.infra.errors import QmPinError

    out = tmp_path / "out"
    with pytest.raises(QmPinError):
        with OutputSet(out) as outs:
            write_text(outs.stage("summary.partial.json"), "failed run")
            raise QmPinError("target not reached (best-found motion written)")
    assert _files(out) == ["summary.partial.json"]
    with pytest.raises(OutputError):  # a write that failed: the set is not complete
        with OutputSet(out) as outs:
            write_text(outs.stage("summary.json"), "x")
            raise OutputError("disk full")
    assert _files(out) == ["summary.partial.json"]


@pytest.mark.parametrize("how", ["current folder", "too many entries"])
def test_a_folder_that_cannot_be_swapped_is_committed_file_by_file(tmp_path, monkeypatch,
                                                                    how):
    import qm_pin.infra.atomic as atomic

    out = tmp_path / "out"
    write_text(out / "summary.json", "old")
    write_text(out / "results.partial.npz", "stale")
    if how == "current folder":  # a shell there would be left in a removed folder
        monkeypatch.chdir(out)
    else:
        monkeypatch.setattr(atomic, "MAX_CARRIED", 0)
    folder = out.stat().st_ino
    with OutputSet(out, stale=("results.partial.npz",)) as outs:
        write_text(outs.stage("summary.json"), "new")
        write_text(outs.stage("results.npz"), "new")
    assert _files(out) == ["results.npz", "summary.json"]
    assert (out / "summary.json").read_text() == "new" and out.stat().st_ino == folder
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


KILL_BETWEEN_RENAMES = """
import errno, os, sys
import qm_pin.infra.atomic as atomic
from qm_pin.infra.atomic import OutputSet, write_text
real, moves = atomic._rename, []
def rename(src, dst, how="replace"):
    if how == "exchange":
        raise OSError(errno.EINVAL, "no exchange here")
    real(src, dst, how)
    if how == "move":
        moves.append(dst)
        if len(moves) == int(sys.argv[2]):
            os._exit(9)   # as SIGKILL: no clean-up at all
atomic._rename = rename
with OutputSet(sys.argv[1]) as outs:
    write_text(outs.stage("summary.json"), "new")
"""


@pytest.mark.parametrize("moves", [1, 2])
def test_the_two_rename_fallback_is_mended_by_the_next_set(tmp_path, moves):
    """Where the file system cannot exchange two names: the old folder is moved aside, the
    new one moved in.  A kill between the two (folder missing) or after them (the old one
    left aside) is mended by the next set on that folder: whole old, or whole new."""
    from qm_pin.infra.atomic import recover

    out = tmp_path / "out"
    write_text(out / "summary.json", "old")
    res = subprocess.run([sys.executable, "-c", KILL_BETWEEN_RENAMES, str(out), str(moves)],
                         env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 9, res.stderr
    assert out.exists() == (moves == 2)
    assert len(list(tmp_path.iterdir())) == 2   # out and/or the leftovers of the kill
    recover(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert (out / "summary.json").read_text() == ("old" if moves == 1 else "new")


def test_a_signal_during_the_commit_lets_the_run_finish(tmp_path, monkeypatch):
    """Under the CLI's handlers: SIGTERM (twice) during the folder's exchange is held, the
    set is committed, and the run is not interrupted afterwards: it says it finished."""
    import qm_pin.infra.atomic as atomic
    from qm_pin.infra.interrupt import committed, received

    real = atomic._rename

    def rename(src, dst, how="replace"):
        if how == "exchange":
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGTERM)
        real(src, dst, how)

    write_text(tmp_path / "out" / "summary.json", "old")
    monkeypatch.setattr(atomic, "_rename", rename)
    with handling_signals():
        with OutputSet(tmp_path / "out") as outs:
            write_text(outs.stage("summary.json"), "new")
        time.sleep(0.1)  # a further signal now is not raised either
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.1)
        assert committed() == [str(tmp_path / "out")] and received() == signal.SIGTERM
    assert (tmp_path / "out" / "summary.json").read_text() == "new"


def test_a_second_signal_at_the_end_does_not_kill_the_program(tmp_path):
    """SIGTERM during the commit of `qm-pin urdf --out`, then another once main() has
    returned: the program reports that it finished and exits 0 (not killed by -15)."""
    code = ("import os, signal, sys, time\n"
            "import qm_pin.infra.atomic as atomic\n"
            "from qm_pin.cli import main\n"
            "real = atomic._rename\n"
            "def rename(src, dst, how='replace'):\n"
            "    if str(dst).endswith('r.urdf'):\n"
            "        os.kill(os.getpid(), signal.SIGTERM)\n"
            "    real(src, dst, how)\n"
            "atomic._rename = rename\n"
            f"sys.argv = ['qm-pin', 'urdf', '--out', {str(tmp_path / 'r.urdf')!r}]\n"
            "status = main()\n"
            "os.kill(os.getpid(), signal.SIGTERM)\n"
            "time.sleep(0.5)\n"
            "sys.exit(status)\n")
    res = subprocess.run([sys.executable, "-c", code], env=dict(os.environ,
                         PYTHONPATH=str(REPO)), capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip().splitlines() == [
        f"qm-pin: finished: results written in {tmp_path / 'r.urdf'} (SIGTERM held until "
        "they were complete)"]
    assert (tmp_path / "r.urdf").read_text().rstrip().endswith("</robot>")
