"""Quintic references: rest-to-rest boundary values, derivatives, and bad options."""

import numpy as np
import pytest

from qm_pin.infra.errors import QmPinError
from qm_pin.sim.trajectory import CHANNELS, Quintic, paper_reference


def test_rest_to_rest_boundaries():
    q = Quintic(0.2, 1.7, t0=0.5, duration=3.0)
    assert q.derivative(0.5) == pytest.approx(0.2)
    assert q.derivative(3.5) == pytest.approx(1.7)
    for order in (1, 2):
        assert q.derivative(np.array([0.0, 0.5, 3.5, 9.0]), order) == pytest.approx(0.0, abs=1e-12)
    assert q.derivative(9.0) == pytest.approx(1.7)
    assert q.derivative(2.0) == pytest.approx(0.2 + 1.5 * 0.5)  # symmetric midpoint


def test_derivatives_match_finite_differences_of_the_lower_order():
    q = Quintic(-1.0, 2.0, t0=0.3, duration=2.0)
    t = np.linspace(0.4, 2.2, 7)
    h = 1e-6
    for order in range(1, 6):
        fd = (q.derivative(t + h, order - 1) - q.derivative(t - h, order - 1)) / (2 * h)
        scale = max(1.0, np.abs(fd).max())
        assert np.allclose(q.derivative(t, order), fd, atol=1e-5 * scale)
    assert np.all(q.derivative(t, 6) == 0.0)


def test_paper_scenario_channels():
    ref = paper_reference(duration=4.0)
    end = ref.values(10.0)[0]
    assert dict(zip(CHANNELS, end)) == pytest.approx(
        {"x": 1, "y": 1, "z": 1, "psi": 0.1, "th1": 1, "th2": 1})
    assert ref.t_end == pytest.approx(4.0)
    assert ref.jets(np.array([0.0, 1.0])).shape == (2, 6, 6)


@pytest.mark.parametrize("kwargs", [{"duration": 0.0}, {"duration": -1.0},
                                    {"t0": -0.1}, {"end": float("nan")}])
def test_bad_quintic_is_a_user_error(kwargs):
    with pytest.raises(QmPinError):
        Quintic(**kwargs)
