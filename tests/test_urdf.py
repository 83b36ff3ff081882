"""The generated URDF: committed copy, parsers, frames, inertias, refusals."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from qm_pin.infra.errors import ModelError
from qm_pin.model.params import TABLE_II
from qm_pin.model.robot import FRAME_NAMES, build_model_from_xml, load_robot, load_urdf_file
from qm_pin.model.urdf import URDF_PATH, generate_urdf


def test_committed_urdf_equals_generator():
    assert URDF_PATH.read_text(encoding="utf-8") == generate_urdf(TABLE_II), (
        "urdf/qm_pin.urdf is stale: run `qm-pin urdf --out urdf/qm_pin.urdf`")


def test_parses_in_yourdfpy():
    urdf = yourdfpy.URDF.load(str(URDF_PATH), load_meshes=False, build_scene_graph=True)
    assert set(urdf.actuated_joint_names) == {"joint1", "joint2"}
    assert {"base", "link0", "link1", "link2", "ee"} <= set(urdf.link_map)


def test_parses_in_pinocchio_free_flyer_with_frames():
    model = load_urdf_file(URDF_PATH)
    assert (model.nq, model.nv) == (9, 8)
    assert model.joints[1].shortname() == "JointModelFreeFlyer"
    for name in FRAME_NAMES:
        assert model.existFrame(name), name


def test_inertias_come_from_the_parameter_set_not_the_mesh(robot):
    model = robot.model
    assert pin.computeTotalMass(model) == pytest.approx(TABLE_II.total_mass, abs=1e-15)
    link2 = model.inertias[model.getJointId("joint2")]
    assert link2.mass == TABLE_II.m2
    expected = TABLE_II.m2 * TABLE_II.L2 ** 2 / 12
    assert np.allclose(np.diag(link2.inertia), [expected, expected, TABLE_II.rod_axial_inertia])
    np.testing.assert_allclose(link2.lever, [0, 0, -TABLE_II.L2 / 2])


def test_other_vehicle_gives_other_urdf():
    heavy = TABLE_II.replace(m2=0.2, L2=0.3)
    model = load_robot(heavy).model
    assert pin.computeTotalMass(model) == pytest.approx(heavy.total_mass)
    assert generate_urdf(heavy) != generate_urdf(TABLE_II)


def test_visual_model_uses_hector_mesh():
    visual = load_robot(TABLE_II, with_visuals=True).visual_model
    meshes = [g.meshPath for g in visual.geometryObjects]
    assert any(p.endswith("quadrotor_base.dae") for p in meshes)


@pytest.mark.parametrize("xml", ["<robot name='x'><link name='a'>", "not xml at all", ""])
def test_malformed_urdf_refused(xml):
    with pytest.raises(ModelError, match="not a usable URDF"):
        build_model_from_xml(xml, "bad.urdf")


def test_missing_urdf_file_refused(tmp_path):
    with pytest.raises(ModelError, match="cannot read URDF"):
        load_urdf_file(tmp_path / "none.urdf")
