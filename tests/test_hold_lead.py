"""The controller's zero-order-hold compensation and the paper scenario's tracking."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qm_pin.model.robot import load_robot
from qm_pin.sim import SimConfig, simulate
from qm_pin.sim.controller import ControllerConfig, predict_half_period
from qm_pin.sim.plant import integrate_casadi


def test_prediction_is_the_same_in_numpy_and_casadi(robot, rng):
    cfg = ControllerConfig(period=1e-3)
    model = load_robot().model
    q = pin.randomConfiguration(model, -np.ones(9), np.ones(9))
    v, v_prev = rng.uniform(-2, 2, 8), rng.uniform(-2, 2, 8)
    q_np, v_np = predict_half_period(cfg, q, v, v_prev, lambda a, b: pin.integrate(model, a, b))
    q_ca, v_ca = predict_half_period(cfg, q, v, v_prev, integrate_casadi)
    np.testing.assert_allclose(np.asarray(q_ca, float).ravel(), q_np, atol=1e-14)
    np.testing.assert_allclose(v_np, v + (v - v_prev) * 0.5)  # a = dv / period, lead = T/2
    assert predict_half_period(ControllerConfig(hold_lead=False), q, v, v_prev, None)[0] is q


def test_hold_lead_removes_the_sampled_data_drift():
    """The paper's 5 s quintics, 3 s simulated: the hold compensation cuts every error."""
    base = dict(duration=5.0, t_final=3.0)
    on = simulate(SimConfig(**base)).summary["tracking"]
    off = simulate(SimConfig(hold_lead=False, **base)).summary["tracking"]
    for c in ("x", "y", "z", "th1", "th2"):
        assert on[c]["max"] < 0.3 * off[c]["max"], c


def test_paper_scenario_exact_controller_tracks_every_channel_below_1mm():
    """The issue's target: `qm-pin simulate --scenario paper --controller exact` keeps every
    channel within 1e-3 (m or rad) after the first 0.1 s."""
    summary = simulate(SimConfig(scenario="paper", controller="exact")).summary
    assert summary["status"] == "ok"
    for channel, err in summary["tracking"].items():
        assert err["max"] < 1e-3, (channel, err["max"])
