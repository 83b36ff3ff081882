"""The controller (eqs. 55-71): one source for numpy and CasADi, exact linearisation, and an
attitude reference (eqs. 56-57) consistent with the exact model."""

import numpy as np
import pinocchio as pin
import pytest

from qm_pin.model.dynamics import exact_functions
from qm_pin.infra.errors import QmPinError
from qm_pin.model.kinematics import R_IB_from_euler, euler_rate_jacobian
from qm_pin.model.params import TABLE_II as P
from qm_pin.model.robot import load_robot, random_state
from qm_pin.sim import controller as C
from qm_pin.sim.plant import PlantConfig, generalized_input
from qm_pin.sim.reference import N_REF, ref_index, reference_function, sample_reference
from qm_pin.sim.trajectory import paper_reference


def _state(rng):
    q, v, _ = random_state(load_robot(P), rng, max_tilt=0.4, speed=0.5)
    return q, v


@pytest.mark.parametrize("model", ["exact", "paper"])
@pytest.mark.parametrize("fb", [None, (1.0, 1.8)])
def test_numpy_and_casadi_controllers_agree(model, fb):
    rng = np.random.default_rng(3)
    cfg = C.ControllerConfig(model=model, xy_feedback=fb)
    f = C.controller_function(P, cfg)
    mb = C.pinocchio_mass_bias(load_robot(P).model)
    for _ in range(5):
        q, v = _state(rng)
        xi, r = rng.normal(size=6) * 0.01, rng.normal(size=N_REF) * 0.1
        ref = C.control(P, cfg, q, v, xi, r, mb)
        for name, value in zip(["W", "W2", "tau_joint", "e", "tilt_cos"], f(q, v, xi, r)):
            assert np.allclose(np.array(value).ravel(), np.atleast_1d(ref[name]),
                               rtol=1e-12, atol=1e-10)


def test_exact_controller_linearises_the_pinocchio_plant():
    """pin.aba under the commanded rotor speeds gives Z_dd, eta_dd, th_dd = U (eqs. 60-71)."""
    rng = np.random.default_rng(4)
    model = load_robot(P).model
    data = model.createData()
    cfg = C.ControllerConfig(model="exact")
    mb = C.pinocchio_mass_bias(model)
    for _ in range(10):
        q, v = _state(rng)
        meas0 = C.measure(q, v)
        r = np.zeros(N_REF)
        for coord in ("x", "y", "z", "phi", "theta", "psi", "th1", "th2"):
            value, rate = C._actual(meas0, coord)
            r[ref_index(coord)] = value + 0.01 * rng.normal()
            r[ref_index(coord, 1)] = rate
            r[ref_index(coord, 2)] = 0.5 * rng.normal()
        xi = rng.normal(size=6) * 0.01
        u = C.control(P, cfg, q, v, xi, r, mb)
        assert np.all(u["W2"] > 0)
        a = pin.aba(model, data, q, v, generalized_input(P, v, u["W"], u["tau_joint"]))
        meas = C.measure(q, v)
        _, U = C.pid_laws(P, cfg, meas, xi, r)
        R = meas.R_IB
        a_I = R @ (a[:3] + np.cross(v[3:6], v[:3]))
        J = euler_rate_jacobian(*meas.eta[:2])
        from qm_pin.model.kinematics import euler_rate_jacobian_dot

        Jd = euler_rate_jacobian_dot(meas.eta[0], meas.eta[1], meas.eta_d[0], meas.eta_d[1])
        eta_dd = np.linalg.solve(J, a[3:6] - Jd @ meas.eta_d)
        got = np.concatenate([[a_I[2]], eta_dd, a[6:8]])
        assert np.allclose(got, U, atol=1e-7 * max(1.0, np.abs(U).max()))


def test_exact_attitude_reference_is_consistent_with_the_model():
    """Along phi_d, theta_d (eqs. 56-57 iterated) the rotors need no x_B, y_B force."""
    ref = paper_reference(duration=3.0)
    t = np.linspace(0.05, 2.95, 9)
    S = sample_reference(P, ref, t, "exact")
    F = exact_functions(P)
    for s in S:
        eta = [s[ref_index(c)] for c in ("phi", "theta", "psi")]
        eta_d = np.array([s[ref_index(c, 1)] for c in ("phi", "theta", "psi")])
        eta_dd = np.array([s[ref_index(c, 2)] for c in ("phi", "theta", "psi")])
        R = R_IB_from_euler(*eta)
        from qm_pin.model.kinematics import euler_rate_jacobian_dot

        J = euler_rate_jacobian(eta[0], eta[1])
        Jd = euler_rate_jacobian_dot(eta[0], eta[1], eta_d[0], eta_d[1])
        quat = pin.Quaternion(R).coeffs()
        q = np.concatenate([[s[ref_index(c)] for c in "xyz"], quat,
                            [s[ref_index("th1")], s[ref_index("th2")]]])
        v_B = R.T @ np.array([s[ref_index(c, 1)] for c in "xyz"])
        w_B = J @ eta_d
        a_I = np.array([s[ref_index(c, 2)] for c in "xyz"])
        a = np.concatenate([R.T @ a_I - np.cross(w_B, v_B), J @ eta_dd + Jd @ eta_d,
                            [s[ref_index("th1", 2)], s[ref_index("th2", 2)]]])
        v = np.concatenate([v_B, w_B, [s[ref_index("th1", 1)], s[ref_index("th2", 1)]]])
        tau = np.array(F["id"](q, v, a)).ravel()
        assert abs(tau[0]) < 1e-6 * abs(tau[2]) and abs(tau[1]) < 1e-6 * abs(tau[2])


def test_reference_derivatives_are_exact():
    """The AD derivatives of phi_d, theta_d match finite differences of the samples."""
    ref = paper_reference(duration=3.0)
    t = np.linspace(0.3, 2.7, 5)
    h = 1e-5
    S0, Sp, Sm = (sample_reference(P, ref, t + d, "exact") for d in (0.0, h, -h))
    for coord in ("phi", "theta"):
        for order in (1, 2):
            i = ref_index(coord, order)
            fd = (Sp[:, i - 1] - Sm[:, i - 1]) / (2 * h)
            assert np.allclose(S0[:, i], fd, atol=1e-6)


def test_paper_reference_differs_from_exact():
    f_exact, f_paper = reference_function(P, "exact"), reference_function(P, "paper")
    jet = paper_reference(duration=3.0).jets(np.array([1.0])).reshape(-1)
    assert not np.allclose(np.array(f_exact(jet)), np.array(f_paper(jet)), atol=1e-9)


def test_bad_controller_options():
    with pytest.raises(QmPinError):
        C.ControllerConfig(model="linear")
    with pytest.raises(QmPinError):
        C.ControllerConfig(period=-1e-3)
    with pytest.raises(QmPinError):
        PlantConfig(motor_lag=0.0)


def test_controller_errata_are_errata():
    from qm_pin.validation.hand_model import Erratum, controller_errata

    errata = controller_errata()
    assert errata and all(isinstance(e, Erratum) for e in errata)
