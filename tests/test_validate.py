"""qm-pin validate: the report, its JSON, its exit status, and that it can fail."""

from __future__ import annotations

import json

import pytest

from qm_pin.model import dynamics
from qm_pin.model import newton_euler as NE
from qm_pin.cli import main
from qm_pin.model.params import TABLE_II
from qm_pin.validation.hand_model import cross_validate, errata, small_angle_error


def test_cli_json_schema_and_pass(tmp_path, capsys):
    out = tmp_path / "v.json"
    assert main(["validate", "--samples", "40", "--seed", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "rnea: inverse dynamics" in text and "Errata" in text
    report = json.loads(out.read_text())
    assert report["samples"] == 40 and report["seed"] == 3
    for c in report["checks"]:
        assert set(c) >= {"name", "max_abs_error", "max_rel_error", "tolerance", "passed"}
        assert c["passed"], c
    names = {c["name"] for c in report["checks"]}
    assert {"rnea: inverse dynamics", "crba: mass matrix", "aba: forward dynamics",
            "eq. 38: arm wrench on quadrotor", "total mass", "centre of mass"} <= names
    for e in report["errata"]:
        assert set(e) >= {"equation", "holds_as_printed", "error_as_printed", "correction"}


def test_errata_list_the_misprints_with_their_errors():
    found = {e.equation: e for e in errata(samples=30, seed=1)}
    for eq in ("eq. 1", "eq. 2", "eqs. 3-5, Table I", "eq. 7", "eq. 12", "eq. 19", "eq. 20",
               "eq. 23", "eq. 28", "eq. 33", "eq. 38", "eqs. 45-47", "eqs. 56-57", "eq. 55"):
        assert eq in found, eq
        assert not found[eq].holds_as_printed
    for eq, e in found.items():
        if e.error_as_printed is not None:
            assert e.error_as_printed > 1e-4, eq
    assert found["eqs. 56-57"].detail["corrected_max_error_rad"] < 1e-12


def test_small_angle_error_grows_with_tilt():
    errors = [small_angle_error(TABLE_II, tilt, samples=20, seed=0)[0] for tilt in (0, 15, 30)]
    assert errors[0] < errors[1] < errors[2]


def test_validation_fails_on_a_wrong_model(monkeypatch):
    """The checks can fail: restore the printed sign of eq. 38 inside the 'exact' model."""
    printed = NE.Misprints(eq38_sign=True)
    original = NE.inverse_dynamics_exact
    monkeypatch.setattr(NE, "inverse_dynamics_exact",
                        lambda p, q, v, a, mp=printed: original(p, q, v, a, printed))
    dynamics.exact_functions.cache_clear()
    try:
        checks = {c.name: c for c in cross_validate(samples=10, seed=0)}
        assert not checks["rnea: inverse dynamics"].passed
        assert not checks["aba: forward dynamics"].passed
    finally:
        monkeypatch.undo()
        dynamics.exact_functions.cache_clear()


def test_cli_rejects_bad_sample_count(capsys):
    assert main(["validate", "--samples", "0"]) == 2
    assert "--samples must be >= 1" in capsys.readouterr().err


@pytest.mark.parametrize("samples", [1, 7])
def test_small_runs_work(samples):
    assert all(c.passed for c in cross_validate(samples=samples, seed=5))
