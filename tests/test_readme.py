"""The README's figures are the tool's: the errata table matches what `errata()` measures."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from qm_pin.validate import errata

README = Path(__file__).resolve().parent.parent / "README.md"
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def _errata_rows() -> dict[str, str]:
    rows, inside = {}, False
    for line in README.read_text(encoding="utf-8").splitlines():
        if line.startswith("| equation | as printed | error as printed |"):
            inside = True
            continue
        if inside and not line.startswith("|"):
            break
        if inside and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0]] = cells[2]
    return rows


# README row label -> the tool's equation label
_LABELS = {"eq. 1": "eq. 1", "eq. 2": "eq. 2", "eqs. 3–5, Table I": "eqs. 3-5, Table I",
           "eq. 7": "eq. 7", "eq. 12": "eq. 12", "eq. 19": "eq. 19", "eq. 20": "eq. 20",
           "eq. 23": "eq. 23", "eq. 28": "eq. 28", "eq. 33": "eq. 33", "eq. 38": "eq. 38",
           "eqs. 38, 42–47": "eqs. 38, 42-47 (link 0)", "eqs. 45–47": "eqs. 45-47",
           "eqs. 56–57": "eqs. 56-57"}


@pytest.fixture(scope="module")
def measured():
    # the same run as `qm-pin validate` (seed 0; the errata use 200 states)
    return {e.equation: e for e in errata(samples=200, seed=0)}


def test_readme_errata_figures_are_measured(measured):
    rows = _errata_rows()
    assert set(_LABELS) <= set(rows), "errata table of the README lost rows"
    for label, name in _LABELS.items():
        shown = float(_NUMBER.search(rows[label]).group())
        value = measured[name].error_as_printed
        assert shown == pytest.approx(value, rel=0.01), (label, shown, value)
