"""The first build of the Pinocchio-CasADi generator says how long it will take and shows
that it is progressing (qm_pin.model.pincasadi.build); tested on a fake slow compiler, never on
the real build (minutes, 4.7 GB)."""

from __future__ import annotations

import io
import re
import time

from qm_pin.infra.interrupt import run_child
from qm_pin.model.pincasadi import build

LINE = re.compile(r"^qm-pin: compiling: (\d+) s elapsed( \(about 1 s in all\)| \(longer than "
                  r"the 1 s expected: the machine is busy or short of memory\))$")


def test_the_reporter_prints_the_elapsed_time_while_a_slow_child_runs():
    out = io.StringIO()
    with build.elapsed_reporter("compiling", 1.0, every=0.4, stream=out):
        run_child(["sleep", "2.2"])
    lines = out.getvalue().splitlines()
    assert 3 <= len(lines) <= 6, lines   # one each 0.4 s of the 2.2 s (5 on an idle machine)
    assert all(LINE.match(line) for line in lines), lines
    assert "about 1 s in all" in lines[0] and "longer than the 1 s expected" in lines[-1]
    seconds = [int(LINE.match(line)[1]) for line in lines]
    assert seconds == sorted(seconds) and seconds[-1] >= 1
    time.sleep(0.6)
    assert out.getvalue().splitlines() == lines  # the reporter stopped with the block


def test_durations_read_as_minutes_and_seconds():
    assert [build.duration_text(s) for s in (0.4, 45, 60, 249, 3600)] == [
        "0 s", "45 s", "1 min", "4 min 9 s", "60 min"]


def _fake_compiler(tmp_path, seconds: float):
    """A 'compiler' that takes ``seconds`` and writes its -o file."""
    exe = tmp_path / "fake-c++"
    exe.write_text("#!/bin/sh\nwhile [ \"$1\" != -o ]; do shift; done\n"
                   f"sleep {seconds}\necho built > \"$2\"\n")
    exe.chmod(0o755)
    return build.Toolchain(compiler=str(exe), cmeel_prefix=tmp_path, casadi_dir=tmp_path,
                           include_dirs=(), definitions=())


def test_a_build_states_its_cost_and_shows_progress(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("QM_PIN_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(build, "PROGRESS_EVERY", 0.3)
    exe = tmp_path / "cache" / "generator-test" / build.EXECUTABLE
    exe.parent.mkdir(parents=True)
    build._compile(_fake_compiler(tmp_path, 1.0), "-O1", exe, verbose=True)
    err = capsys.readouterr().err.splitlines()
    # no build recorded here: the measured figure of benchmarks/README.md
    assert "about 4 min 9 s and 4.7 GB of memory" in err[0], err
    progress = [line for line in err if " elapsed (about 4 min 9 s in all)" in line]
    assert len(progress) >= 2, err
    assert err[-1].startswith("qm-pin: generator built in "), err
    assert exe.read_text() == "built\n"
    # the next estimate is the build recorded in the cache
    assert 1.0 <= build.estimated_build_seconds() < 30.0
    (exe.parent / "build_seconds.txt").write_text("100.0\n")
    assert build.estimated_build_seconds() == 100.0
