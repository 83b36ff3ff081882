"""Terminal output: short human tables, `--json -`, `--quiet`, tqdm progress bars."""

from __future__ import annotations

import io
import json

import pytest

from qm_pin.cli import main
from qm_pin.infra.report import emit_json, fmt, progress_bar, simulation_table, table

SHORT_SIM = ["simulate", "--controller", "paper", "--t-final", "0.2", "--duration", "2",
             "--no-html"]


def test_table_aligns_and_formats_cells():
    text = table(("name", "value"), [("a", 1.23456e-7), ("long name", None), ("c", 2.5)])
    lines = text.splitlines()
    assert lines[0].startswith("name") and len({len(line) for line in lines}) == 1
    assert "1.23e-07" in lines[1] and "n/a" in lines[2] and lines[3].endswith("2.5")
    assert fmt(True) == "yes" and fmt(float("nan")) == "nan"


def test_simulation_table_shows_the_summary_figures():
    summary = {"status": "ok", "sim_time_s": 7.0, "wall_time_s": 0.02,
               "real_time_factor": 350.0, "max_rotor_speed": 240.5,
               "saturated_time_s": 0.0, "tracking_from_s": 0.1,
               "tracking": {"x": {"rms": 3.1e-5, "max": 5.4e-5},
                            "th2": {"rms": None, "max": None}}}
    text = simulation_table(summary, {"results": "out/results.npz"})
    assert "status: ok" in text and "350x real time" in text
    x_row = next(line for line in text.splitlines() if line.startswith("x "))
    assert x_row.split()[-2:] == ["3.10e-05", "5.40e-05"]
    assert "results  out/results.npz" in text and "{" not in text


def test_emit_json_to_stdout_and_file(tmp_path):
    stream = io.StringIO()
    assert emit_json({"a": 1.5}, "-", stream=stream) is None
    assert json.loads(stream.getvalue()) == {"a": 1.5}
    path = emit_json({"b": [1, 2]}, str(tmp_path / "r.json"))
    assert json.loads(path.read_text()) == {"b": [1, 2]}
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]  # no temporary file left


def test_progress_bar_is_silent_off_a_terminal_and_reaches_the_total():
    quiet = io.StringIO()  # not a terminal: tqdm draws nothing (no carriage returns in logs)
    bar = progress_bar(2.0, stream=quiet)
    for t in (0.5, 1.0, 2.0):
        bar(t)
    bar.close()
    assert quiet.getvalue() == ""
    shown = io.StringIO()
    bar = progress_bar(2.0, stream=shown, disable=False)
    for t in (0.5, 1.0, 1.0, 3.0):  # repeated and past-the-end times are clipped
        bar(t)
    bar.close()
    assert "100%" in shown.getvalue() and "t = 2.00/2.00 s" in shown.getvalue()


def test_simulate_prints_a_table_json_or_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(SHORT_SIM + ["--out", str(out)]) == 0
    text = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert "status: ok" in text and "tracking error (t >= 0.1 s)" in text
    assert f"{summary['tracking']['z']['max']:.2e}" in text
    assert str(out / "summary.json") in text and "{" not in text

    assert main(SHORT_SIM + ["--out", str(out), "--json", "-"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed.keys() == summary.keys() and printed["status"] == "ok"
    assert printed["tracking"]["z"]["max"] == pytest.approx(summary["tracking"]["z"]["max"],
                                                            rel=1e-9)

    assert main(SHORT_SIM + ["--out", str(out), "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""


def test_validate_json_dash_and_quiet(tmp_path, capsys):
    assert main(["validate", "--samples", "5", "--json", "-"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["samples"] == 5 and report["passed"]
    assert main(["validate", "--samples", "5", "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    target = tmp_path / "v.json"
    assert main(["validate", "--samples", "5", "--json", str(target)]) == 0
    text = capsys.readouterr().out
    assert "rnea: inverse dynamics" in text and str(target) in text
    assert json.loads(target.read_text())["samples"] == 5


def test_optimize_json_dash_matches_summary(tmp_path, capsys):
    out = tmp_path / "opt"
    assert main(["optimize", "--knots", "10", "--out", str(out), "--no-html",
                 "--json", "-"]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads((out / "summary.json").read_text())
    assert printed["cost"] == pytest.approx(written["cost"], rel=1e-12)
    assert printed["status"] == written["status"] and printed["problem"] == "canonical"


def test_progress_bar_shows_in_a_jupyter_kernel():
    """In a notebook the bar is drawn (widget with ipywidgets, else text), not disabled."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    import os
    from pathlib import Path

    root = str(Path(__file__).resolve().parent.parent)
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(
        f"import sys; sys.path.insert(0, {root!r})\n"
        "from qm_pin.infra.report import progress_bar\n"
        "bar = progress_bar(1.0)\n"
        "for t in (0.25, 0.5, 1.0):\n    bar(t)\n"
        "bar.close()")]
    env_path = os.environ.get("PYTHONPATH")
    nbclient.NotebookClient(nb, timeout=60, kernel_name="python3",
                            resources={"metadata": {"path": root}}).execute()
    outputs = nb.cells[0].outputs
    assert outputs, f"no output in the notebook (PYTHONPATH={env_path})"
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    widget = any(o.get("output_type") == "display_data" for o in outputs)
    assert widget or "100%" in text, outputs
