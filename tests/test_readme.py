"""The README's and the documentation's figures are the tool's, and the README's commands are
the tool's commands.

The figures that left the README live in the documentation pages, and are checked there:
the errata table of docs/validation.md here (what `errata()` measures), the MuJoCo table of
the same page in tests/test_mujoco.py, the tracking table of docs/simulation.md in
tests/test_notebook.py.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from qm_pin.cli import build_parser
from qm_pin.validation.hand_model import errata

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
VALIDATION = ROOT / "docs" / "validation.md"  # the errata table
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def _errata_rows() -> dict[str, str]:
    rows, inside = {}, False
    for line in VALIDATION.read_text(encoding="utf-8").splitlines():
        if line.startswith("| equation | as printed | error as printed |"):
            inside = True
            continue
        if inside and not line.startswith("|"):
            break
        if inside and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0]] = cells[2]
    return rows


# the page's row label -> the tool's equation label
_LABELS = {"eq. 1": "eq. 1", "eq. 2": "eq. 2", "eqs. 3–5, Table I": "eqs. 3-5, Table I",
           "eq. 7": "eq. 7", "eq. 12": "eq. 12", "eq. 19": "eq. 19", "eq. 20": "eq. 20",
           "eq. 23": "eq. 23", "eq. 28": "eq. 28", "eq. 33": "eq. 33", "eq. 38": "eq. 38",
           "eqs. 38, 42–47": "eqs. 38, 42-47 (link 0)", "eqs. 45–47": "eqs. 45-47",
           "eqs. 56–57": "eqs. 56-57"}


@pytest.fixture(scope="module")
def measured():
    # the same run as `qm-pin validate` (seed 0; the errata use 200 states)
    return {e.equation: e for e in errata(samples=200, seed=0)}


def test_errata_figures_are_measured(measured):
    rows = _errata_rows()
    assert set(_LABELS) <= set(rows), "the errata table of docs/validation.md lost rows"
    for label, name in _LABELS.items():
        shown = float(_NUMBER.search(rows[label]).group())
        value = measured[name].error_as_printed
        assert shown == pytest.approx(value, rel=0.01), (label, shown, value)


def _readme_commands() -> list[list[str]]:
    """Every `qm-pin ...` command the README shows in inline code (the tour, the links)."""
    text = README.read_text(encoding="utf-8")
    return [shlex.split(m.replace("\n", " "))[1:]
            for m in re.findall(r"`(qm-pin [^`]+)`", text, flags=re.DOTALL)]


def test_readme_commands_are_the_tools(capsys):
    """Each command the README shows parses with the `qm-pin` parser (no option it lacks, no
    value it refuses), so the tour cannot drift from the command line."""
    commands = _readme_commands()
    assert {c[0] for c in commands} >= {"validate", "simulate", "optimize", "mpc", "study",
                                         "view", "urdf"}
    for argv in commands:
        try:
            args = build_parser(argv[0]).parse_args(argv)
        except SystemExit as exc:  # argparse's error: the README names a wrong option
            raise AssertionError(f"qm-pin {' '.join(argv)}: {capsys.readouterr().err}") from exc
        assert args.func, argv


def test_readme_shows_where_to_look_after_the_main_command():
    text = README.read_text(encoding="utf-8")
    main = re.search(r"qm-pin simulate --out (\S+)", text).group(1)
    assert f"{main}/results.html" in text  # the file to open after `simulate`


def test_readme_commands_are_the_ones_ci_runs():
    """The README's test command is the line .ci/run runs, verbatim; both commands start from
    a new venv with Python 3.11 alone."""
    text = README.read_text(encoding="utf-8")
    commands = [ln for ln in text.splitlines() if ln.startswith("python3.11 -m venv .venv && ")]
    assert len(commands) == 2, commands
    main_job, tests = commands
    assert "qm-pin validate" in main_job and "qm-pin simulate" in main_job
    assert "pytest" in tests
    ci = (README.parent / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert tests in ci
