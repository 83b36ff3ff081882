"""The CasADi port of Pinocchio's ABA (qm_pin.model.aba) against pin.aba."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qm_pin.model.aba import aba_function, aba_numpy
from qm_pin.infra.errors import ModelError
from qm_pin.model.params import TABLE_II
from qm_pin.model.robot import load_robot, random_state
from qm_pin.model.urdf import generate_urdf


@pytest.mark.parametrize("params", [TABLE_II, TABLE_II.replace(L1=0.3, m2=0.2, g=3.7)])
def test_aba_equals_pinocchio(params, rng):
    robot = load_robot(params)
    model, data = robot.model, robot.data()
    f = aba_function(model)
    for _ in range(50):
        q, v, _ = random_state(robot, rng)
        tau = rng.uniform(-2, 2, 8)
        ref = pin.aba(model, data, q, v, tau)
        scale = max(1.0, np.abs(ref).max())
        np.testing.assert_allclose(np.asarray(f(q, v, tau)).ravel(), ref, atol=1e-12 * scale)
        np.testing.assert_allclose(aba_numpy(model, q, v, tau), ref, atol=1e-12 * scale)


def test_unsupported_models_are_refused():
    fixed_base = pin.buildModelFromXML(generate_urdf(TABLE_II))  # no free-flyer root
    with pytest.raises(ModelError, match="root joint must be a free flyer"):
        aba_function(fixed_base)
