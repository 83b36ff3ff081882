"""One home for the paper's rotor layout: qm_pin.model.thrusters.paper_layout.

The mixer of eq. 55, the OCP's thrust map, the viewer's rotor arrows, the example thruster
file and the Crocoddyl benchmark's rotors are each compared with that one source (not with
a second typed copy), and a changed layout moves them all.
"""

from __future__ import annotations

import importlib.util
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from qm_pin.model.actuation import GYRO_SIGNS, mixer_matrix
from qm_pin.model.params import TABLE_II
from qm_pin.model.thrusters import allocation_matrix, layout_from_toml, paper_layout, paper_toml
from qm_pin.viewer.scene import rotor_positions

ROOT = Path(__file__).resolve().parents[1]
OTHER = replace(TABLE_II, d=0.31, Kd=4.1e-7)      # a changed vehicle: everything must follow


@pytest.mark.parametrize("p", [TABLE_II, OTHER])
def test_mixer_is_the_layouts_wrench_map(p):
    """G of eq. 55 = rows (F_z, M_x, M_y, M_z) of the allocation matrix times b (F = b W^2)."""
    A = allocation_matrix(paper_layout(p))
    np.testing.assert_allclose(mixer_matrix(p), p.b * A[2:6], rtol=1e-13, atol=0)
    assert np.all(A[0:2] == 0)                           # no rotor pushes sideways


@pytest.mark.parametrize("p", [TABLE_II, OTHER])
def test_ocp_thrust_map_is_the_layouts(p):
    from ocp.model import thrust_map

    S, A = thrust_map(p), allocation_matrix(paper_layout(p))
    n = A.shape[1]
    np.testing.assert_array_equal(S[:6, :n], A)
    np.testing.assert_array_equal(S[6:, n:], np.eye(S.shape[0] - 6))


@pytest.mark.parametrize("p", [TABLE_II, OTHER])
def test_viewer_rotor_arrows_sit_on_the_layouts_rotors(p):
    expected = [t.position_B for t in paper_layout(p).thrusters]
    np.testing.assert_array_equal(rotor_positions(p), expected)


def test_gyroscopic_signs_are_the_rotor_spins():
    assert GYRO_SIGNS == tuple(float(t.spin) for t in paper_layout(TABLE_II).thrusters)


def test_example_thruster_file_is_current():
    path = ROOT / "examples" / "paper_thrusters.toml"
    assert path.read_text(encoding="utf-8") == paper_toml(), (
        "examples/paper_thrusters.toml is stale: python -m qm_pin.model.thrusters > " + str(path))
    assert layout_from_toml(path).thrusters == paper_layout(TABLE_II).thrusters


def test_crocoddyl_benchmark_takes_the_layouts_rotors():
    spec = importlib.util.spec_from_file_location("bench_ocp", ROOT / "benchmarks" / "bench_ocp.py")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        bench = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(bench)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    for p in (TABLE_II, OTHER):
        layout = paper_layout(p)
        cfg = bench.rotor_config(layout)
        assert cfg["rotor_positions"] == [list(t.position_B) for t in layout.thrusters]
        assert cfg["ctorque"] == p.Kd / p.b
        # Crocoddyl: CW (yaw sign +1) gives +ctorque F about z_B = the layout's drag moment
        A = allocation_matrix(layout)
        np.testing.assert_allclose(np.array(cfg["yaw_signs"]) * cfg["ctorque"], A[5], rtol=1e-15)
