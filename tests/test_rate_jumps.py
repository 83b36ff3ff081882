"""The attitude-rate jumps of the reference (quintic jerk jumps) and their pulses."""

from __future__ import annotations

import numpy as np
import pytest

from qm_pin.model.params import TABLE_II
from qm_pin.sim import SimConfig, simulate
from qm_pin.sim.reference import add_rate_jumps, kick_velocity, ref_index, sample_reference
from qm_pin.sim.trajectory import Quintic, paper_reference


def test_one_sided_limits_of_the_jerk():
    q = Quintic(0.0, 1.0, 1.0, 2.0)
    jerk = 60.0 / 2.0 ** 3
    assert q.derivative(1.0, 3, "right") == pytest.approx(jerk)
    assert q.derivative(1.0, 3, "left") == 0.0
    assert q.derivative(3.0, 3, "left") == pytest.approx(jerk)
    assert q.derivative(3.0, 3, "right") == 0.0
    # position, velocity, acceleration are continuous: both sides agree
    for order in (0, 1, 2):
        for t in (1.0, 3.0):
            assert q.derivative(t, order, "left") == pytest.approx(q.derivative(t, order))


def test_pulses_carry_exactly_the_rate_jump():
    ref = paper_reference(2.0)
    t = np.arange(0, 3.0, 1e-3)
    R = sample_reference(TABLE_II, ref, t)
    R2 = add_rate_jumps(TABLE_II, ref, t, R, window=0.02, kick_time=None)
    for t_j in ref.jump_times():
        left = sample_reference(TABLE_II, ref, [t_j], side="left")[0]
        right = sample_reference(TABLE_II, ref, [t_j], side="right")[0]
        k0 = int(round(t_j / 1e-3))
        for c in ("phi", "theta"):
            delta = right[ref_index(c, 1)] - left[ref_index(c, 1)]
            assert abs(delta) > 1e-3  # the quintics' jerk does make the rate jump
            assert R2[k0, ref_index(c, 1)] == pytest.approx(left[ref_index(c, 1)], abs=1e-12)
            window = slice(k0, k0 + 20)
            assert (R2[window, ref_index(c, 2)] - R[window, ref_index(c, 2)]).sum() * 1e-3 \
                == pytest.approx(delta, rel=1e-12)
    # outside the windows nothing changes; angles never change
    np.testing.assert_array_equal(R2[:, ref_index("theta")], R[:, ref_index("theta")])
    np.testing.assert_array_equal(R2[1000:1990], R[1000:1990])


def test_pulses_and_kick_compensation_reduce_the_open_loop_drift():
    """Short paper scenario (2 s quintics, 4 s simulated): X and Y drift less with the
    pulses and the kick compensation than without them."""
    base = dict(duration=2.0, t_final=4.0)
    full = simulate(SimConfig(**base)).summary["tracking"]
    off = simulate(SimConfig(rate_jumps=False, **base)).summary["tracking"]
    for c in ("x", "y"):
        assert full[c]["max"] < 0.5 * off[c]["max"], c


def test_kick_velocity_conserves_pinocchio_momentum(robot, rng):
    """A body-rate jump dw, joints still, at zero momentum: the body velocity dv that keeps
    Pinocchio's linear momentum zero is kick_velocity's."""
    import pinocchio as pin

    from qm_pin.model.kinematics import R_IB_from_euler, euler_rate_jacobian

    model, data = robot.model, robot.data()
    ref = paper_reference(5.0)
    for t_j in (0.0, 5.0, 2.3):
        sample = sample_reference(TABLE_II, ref, [t_j])[0]
        eta = [sample[ref_index(c)] for c in ("phi", "theta", "psi")]
        d_rates = rng.uniform(-0.1, 0.1, 2)
        R_IB = R_IB_from_euler(*eta)
        q = np.concatenate([[0, 0, 0], pin.Quaternion(R_IB).coeffs(),
                            [sample[ref_index("th1")], sample[ref_index("th2")]]])
        dw_B = euler_rate_jacobian(eta[0], eta[1]) @ [*d_rates, 0.0]
        # linear momentum is linear in v: solve h_lin(v_B, dw_B) = 0 for v_B
        def h_lin(v_B, q=q, dw_B=dw_B):
            v = np.concatenate([v_B, dw_B, [0.0, 0.0]])
            return pin.computeCentroidalMomentum(model, data, q, v).linear.copy()
        base = h_lin(np.zeros(3))
        Jm = np.column_stack([h_lin(e) - base for e in np.eye(3)])
        v_B = np.linalg.solve(Jm, -base)
        np.testing.assert_allclose(kick_velocity(TABLE_II, sample, *d_rates), R_IB @ v_B,
                                   atol=1e-12)
