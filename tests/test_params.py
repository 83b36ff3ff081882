"""The parameter set: Table II values, immutability, TOML round trip, refusals."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qm_pin.cli import main
from qm_pin.infra.errors import ParameterError
from qm_pin.model.params import TABLE_II, TABLE_III, Params


def test_table_ii_check_figure():
    assert TABLE_II.total_mass == pytest.approx(0.606, abs=1e-12)
    assert TABLE_II.m == 0.486 and TABLE_II.L2 == 0.2 and TABLE_II.b == 2.9842e-5


def test_table_iii_gains():
    assert (TABLE_III.theta.Kp, TABLE_III.theta.Kd, TABLE_III.theta.Ki) == (115, 0.01, 0.01)
    assert (TABLE_III.z.Kp, TABLE_III.z.Kd, TABLE_III.z.Ki) == (16, 1, 8)


def test_immutable():
    with pytest.raises(dataclasses.FrozenInstanceError):
        TABLE_II.m = 1.0  # type: ignore[misc]


def test_iz_equal_ix_plus_iy_is_accepted():
    # Table II has Iz = Ix + Iy; in floating point Ix + Iy - Iz < 0 by ~1e-18.
    assert TABLE_II.Ix + TABLE_II.Iy - TABLE_II.Iz < 0
    Params()  # must not raise


@pytest.mark.parametrize("field,value,words", [
    ("m", -0.1, "'m' must be > 0"),
    ("L1", 0.0, "'L1' must be > 0"),
    ("Ix", math.nan, "'Ix' must be finite"),
    ("b1", -1.0, "'b1' must be >= 0"),
    ("d", "wide", "'d' must be a number"),
    ("Iz", 1.0, "'Iz' violates the triangle inequality"),
])
def test_bad_values_are_refused_naming_the_field(field, value, words):
    with pytest.raises(ParameterError, match=words):
        TABLE_II.replace(**{field: value})


def test_unknown_key_refused(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("m = 0.5\nmass_arm = 0.1\n")
    with pytest.raises(ParameterError, match="unknown parameter.*mass_arm"):
        Params.from_toml(path)


def test_malformed_toml_refused(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("m = = 0.5\n")
    with pytest.raises(ParameterError, match="not valid TOML"):
        Params.from_toml(path)


def test_toml_round_trip_and_partial_file(tmp_path):
    path = tmp_path / "p.toml"
    TABLE_II.replace(m2=0.1).to_toml(path)
    assert Params.from_toml(path) == TABLE_II.replace(m2=0.1)
    partial = tmp_path / "partial.toml"
    partial.write_text("[params]\nm = 0.6\n")
    assert Params.from_toml(partial) == TABLE_II.replace(m=0.6)


@settings(max_examples=30, deadline=None)
@given(m=st.floats(0.01, 10.0), L2=st.floats(0.01, 2.0), Ir=st.floats(0.0, 1e-3))
def test_toml_round_trip_is_exact(tmp_path_factory, m, L2, Ir):
    p = TABLE_II.replace(m=m, L2=L2, Ir=Ir)
    path = tmp_path_factory.mktemp("rt") / "p.toml"
    p.to_toml(path)
    assert Params.from_toml(path) == p


def test_cli_bad_parameter_file_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("m = -1\n")
    assert main(["urdf", "--params", str(path), "--out", str(tmp_path / "x.urdf")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "'m' must be > 0" in err and "Traceback" not in err
    assert not (tmp_path / "x.urdf").exists()
