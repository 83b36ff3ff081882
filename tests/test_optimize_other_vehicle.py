"""`qm-pin optimize --urdf --thrusters --ee`: the OCP of `ocp` on any URDF + thruster layout
(qm_pin.model.multibody); on the paper's own URDF it finds the canonical optimum of the hand
model."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from qm_pin.cli import main
from qm_pin.infra.errors import ParameterError
from qm_pin.model.params import TABLE_II
from qm_pin.model.thrusters import layout_from_toml, paper_layout

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
URDF = Path(__file__).resolve().parent.parent / "urdf" / "qm_pin.urdf"


def test_example_layout_is_the_paper_layout():
    assert layout_from_toml(EXAMPLES / "paper_thrusters.toml").thrusters == \
        paper_layout(TABLE_II).thrusters


@pytest.mark.parametrize("text,words", [
    ("name = 'x'\n", "no \\[\\[thruster\\]\\] tables"),
    ("[[thruster]]\nposition = [0, 0]\naxis = [0, 0, 1]\nspin = 1\nc_f = 1.0\nc_m = 0.0\n"
     "f_min = 0.0\nf_max = 1.0\n", "thruster 1: position and axis must be 3 finite numbers"),
    ("[[thruster]]\nposition = [0, 0, 0]\naxis = [0, 0, 2]\nspin = 1\nc_f = 1.0\nc_m = 0.0\n"
     "f_min = 0.0\nf_max = 1.0\n", "thruster 1: axis_B must be a unit vector"),
    ("[[thruster]]\nposition = [0, 0, 0]\naxis = [0, 0, 1]\nspin = 1\n", "thruster 1: missing"),
])
def test_bad_layouts_are_refused(tmp_path, text, words):
    path = tmp_path / "t.toml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=words):
        layout_from_toml(path)


def test_paper_urdf_reaches_the_canonical_optimum(tmp_path, capsys):
    out = tmp_path / "reach"
    assert main(["optimize", "--urdf", str(URDF), "--thrusters",
                 str(EXAMPLES / "paper_thrusters.toml"), "--ee", "ee", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["ee_final_error_m"] < 1e-3
    from ocp import canonical, solve

    reference = solve(canonical(), "ipopt")
    assert summary["cost"] == pytest.approx(reference.summary()["cost"], rel=1e-6)


def test_missing_pieces_are_named(capsys):
    assert main(["optimize", "--urdf", str(URDF)]) == 2
    assert "--urdf FILE, --thrusters TOML and --ee FRAME" in capsys.readouterr().err
    assert main(["optimize", "--vehicle", "borinot", "--track"]) == 2
    assert "--track needs the paper's vehicle" in capsys.readouterr().err
