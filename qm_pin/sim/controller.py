"""The paper's feedback-linearising controller (Section III, eqs. 55-71), two internal models.

Inputs: the measured state ``(q, v)`` (Pinocchio convention), the six error integrals ``xi``
(controller states) and one reference sample ``r`` (:mod:`qm_pin.sim.reference`: desired
X, Y, Z, phi, theta, psi, th1, th2 with two derivatives each, and F_mq_I / m).
Outputs: commanded rotor speeds W (rad/s, eq. 55), joint torques (N m), the tracking errors
``e`` (their integral is ``xi``) and ``cos(phi) cos(theta)`` (the divisor of eq. 59).

Each controlled channel c in (Z, phi, theta, psi, th1, th2) gets the PID law
(eqs. 60, 63, 65, 67, 69, 71, Table III gains)

    U_c = c_dd_d + Kp e_c + Kd e_c_dot + Ki int(e_c),   e_c = c_d - c,

and the inputs are chosen so that c_dd = U_c in the controller's model:

* ``paper``: the paper's laws as printed (corrected): T from eq. (59), Ta from eqs. (62),
  (64), (66) (Euler rates for body rates, ``psi_dot`` for the misprinted ``psi``),
  T_m1, T_m2 from eqs. (68), (70); F_mq, M_mq and N_1, N_2 are the paper model's
  (:func:`qm_pin.model.newton_euler.inverse_dynamics_paper`) at the commanded accelerations
  (X_dd, Y_dd the desired ones).
* ``exact``: the same linearisation on the model that equals Pinocchio.  The arm's wrench
  depends on the accelerations (F_mq of eqs. 59-66 contains X_dd, Y_dd, the body and joint
  accelerations), an algebraic loop that is solved exactly: with the Euler accelerations
  U_eta (body ``w_dot = J U_eta + J_dot eta_dot``), Z_dd = U_z and th_dd = U_th fixed, the two
  free accelerations X_dd, Y_dd follow from the two rows of ``M(q) a + b(q, v) = tau`` that
  the rotors cannot act on (body x and y force = 0); the remaining rows give T, Ta, T_m.

Rotor gyroscopic torque (eqs. 62, 64: ``Ir Omega``) depends on the rotor speeds it helps to
set; the loop is closed by four fixed-point passes of the mixer (each pass shrinks the
residual by ~1e-5 near hover).  An optional outer loop adds position feedback on X and Y
to the desired accelerations of eqs. (56)-(57) (the paper leaves X, Y open loop).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np
import pinocchio as pin

from ..model import _math as M
from ..infra import checks as C
from ..model import newton_euler as NE
from ..model.actuation import GYRO_SIGNS, mixer_matrix
from ..model.kinematics import euler_rate_jacobian, euler_rate_jacobian_dot
from ..model.params import TABLE_III, Gains, Params
from .layout import REF
from .reference import asin, atan2, attitude_from_constraints, ref_index

#: Controlled channels, in the order of the integrals ``xi`` and errors ``e``.
CONTROLLED = ("z", "phi", "theta", "psi", "th1", "th2")
MODELS = ("paper", "exact")
#: Fixed-point passes of the mixer that close the rotor-gyroscopic loop.
GYRO_PASSES = 4

#: ``mass_bias(q, v, a) -> (M, M a + b)``: the mass matrix (only its first three columns,
#: the base's linear motion, are used) and the inverse dynamics at ``a`` (gravity included).
MassBias = Callable[[object, object, object], tuple[object, object]]


@dataclass(frozen=True)
class ControllerConfig:
    """Controller options.

    Attributes:
        model: internal model, ``paper`` (small-angle) or ``exact`` (equals Pinocchio).
        gains: PID gains per channel (Table III).
        xy_feedback: ``(Kp, Kd)`` of an outer position loop on X and Y (1/s^2, 1/s), or None
            for the paper's open-loop X/Y.
        period: sampling period of the controller, s (integrals by forward Euler).
        hold_lead: compensate the zero-order hold of the rotor commands: evaluate the laws
            at the state predicted half a period ahead, against the reference there
            (:func:`predict_half_period`).  False: the plain sampled controller.
    """

    model: str = "exact"
    gains: Gains = field(default_factory=lambda: TABLE_III)
    xy_feedback: tuple[float, float] | None = None
    period: float = 1e-3
    hold_lead: bool = True

    @property
    def lead(self) -> float:
        """How far ahead (s) the laws are evaluated: period / 2 with ``hold_lead``, else 0."""
        return 0.5 * self.period if self.hold_lead else 0.0

    def __post_init__(self) -> None:
        C.choice("model", self.model, MODELS)
        C.instance("gains", self.gains, Gains, "a qm_pin.model.params.Gains")
        C.number("period", self.period, 0.0, 1.0, lo_open=True, unit="s")
        C.flag("hold_lead", self.hold_lead)
        if self.xy_feedback is not None:
            for g, what in zip(C.vector("xy_feedback", self.xy_feedback, 2), ("Kp", "Kd")):
                C.number(f"xy_feedback {what}", g, 0.0, 1e4)


# ----------------------------------------------------------------------------- helpers
def _vec(xs):
    return ca.vertcat(*xs) if M.is_symbolic(*xs) else np.array(xs, dtype=float)


def _fmax(a, b):
    return ca.fmax(a, b) if M.is_symbolic(a, b) else np.maximum(a, b)


def euler_from_R(R_IB) -> tuple:
    """ZYX Euler angles (phi, theta, psi) of R_IB = Rz(psi) Ry(theta) Rx(phi), rad."""
    phi = atan2(R_IB[2, 1], R_IB[2, 2])
    theta = asin(-R_IB[2, 0])
    psi = atan2(R_IB[1, 0], R_IB[0, 0])
    return phi, theta, psi


def euler_rates(phi, theta, w_B):
    """eta_dot = J(eta)^-1 w_B (inverse of eq. 2, corrected), rad/s."""
    s, c, t = M.sin(phi), M.cos(phi), M.sin(theta) / M.cos(theta)
    return _vec([w_B[0] + s * t * w_B[1] + c * t * w_B[2],
                 c * w_B[1] - s * w_B[2],
                 (s * w_B[1] + c * w_B[2]) / M.cos(theta)])


@dataclass
class Measured:
    """The measured state in both coordinate sets (I position, ZYX Euler, body rates)."""

    q: object
    v: object
    R_IB: object
    eta: object  #: (phi, theta, psi), rad
    eta_d: object  #: Euler rates, rad/s
    p_I: object  #: body CoM position in I, m
    pd_I: object  #: its velocity in I, m/s


def measure(q, v) -> Measured:
    """Convert a Pinocchio state to the paper's coordinates."""
    R_IB = M.quat_to_R(q[3], q[4], q[5], q[6])
    phi, theta, psi = euler_from_R(R_IB)
    w_B = _vec([v[3], v[4], v[5]])
    eta_d = euler_rates(phi, theta, w_B)
    p_I = _vec([q[0], q[1], q[2]])
    pd_I = M.mv(R_IB, _vec([v[0], v[1], v[2]]))
    return Measured(q, v, R_IB, _vec([phi, theta, psi]), eta_d, p_I, pd_I)


def _actual(meas: Measured, coord: str) -> tuple:
    """(value, rate) of one coordinate of the measured state."""
    if coord in ("x", "y", "z"):
        i = "xyz".index(coord)
        return meas.p_I[i], meas.pd_I[i]
    if coord in ("phi", "theta", "psi"):
        i = ("phi", "theta", "psi").index(coord)
        return meas.eta[i], meas.eta_d[i]
    i = 7 if coord == "th1" else 8
    return meas.q[i], meas.v[i - 1]


def desired_attitude(p: Params, cfg: ControllerConfig, meas: Measured, r) -> tuple:
    """(phi_d, theta_d): the reference's, or eqs. (56)-(57) with X/Y feedback added."""
    if cfg.xy_feedback is None:
        return r[ref_index("phi")], r[ref_index("theta")]
    kp, kd = cfg.xy_feedback
    a_cmd = []
    for coord in ("x", "y"):
        pos, rate = _actual(meas, coord)
        a_cmd.append(r[ref_index(coord, 2)] + kp * (r[ref_index(coord)] - pos)
                     + kd * (r[ref_index(coord, 1)] - rate))
    a_I = _vec([a_cmd[0], a_cmd[1], r[ref_index("z", 2)]])
    F_part = REF.slices["F_mq_over_m"]
    F = _vec([r[i] for i in range(F_part.start, F_part.stop)])
    return attitude_from_constraints(a_I, F, r[ref_index("psi")], p.g)


def pid_laws(p: Params, cfg: ControllerConfig, meas: Measured, xi, r) -> tuple:
    """Errors e (6) and commanded accelerations U (6) of eqs. (60)-(71) (Euler angles)."""
    phi_d, theta_d = desired_attitude(p, cfg, meas, r)
    errors, U = [], []
    for i, coord in enumerate(CONTROLLED):
        pos, rate = _actual(meas, coord)
        target = {"phi": phi_d, "theta": theta_d}.get(coord, r[ref_index(coord)])
        e = target - pos
        e_dot = r[ref_index(coord, 1)] - rate
        k = getattr(cfg.gains, coord)
        errors.append(e)
        U.append(r[ref_index(coord, 2)] + k.Kp * e + k.Kd * e_dot + k.Ki * xi[i])
    return errors, U


# ----------------------------------------------------------------------------- models
def _gyro_free_wrench_paper(p: Params, meas: Measured, U, r) -> tuple:
    """(T, Ta without rotor gyro, T_m, rates for the gyro term) of eqs. (59)-(70)."""
    x = _vec([meas.p_I[0], meas.p_I[1], meas.p_I[2], meas.eta[0], meas.eta[1], meas.eta[2],
              meas.q[7], meas.q[8]])
    xd = _vec([meas.pd_I[0], meas.pd_I[1], meas.pd_I[2], meas.eta_d[0], meas.eta_d[1],
               meas.eta_d[2], meas.v[6], meas.v[7]])
    xdd = _vec([r[ref_index("x", 2)], r[ref_index("y", 2)], U[0], U[1], U[2], U[3], U[4],
                U[5]])
    gen = NE.inverse_dynamics_paper(p, x, xd, xdd)  # [F_I, M_B, T_m]: F_I = m a + m g - F_mq
    tilt = M.cos(meas.eta[0]) * M.cos(meas.eta[1])
    T = gen[2] / tilt  # eq. 59
    return T, _vec([gen[3], gen[4], gen[5]]), _vec([gen[6], gen[7]]), meas.eta_d


def _gyro_free_wrench_exact(p: Params, meas: Measured, U, mass_bias: MassBias) -> tuple:
    """Exact linearisation: solve the 2 unactuated rows of M a + b = tau for X_dd, Y_dd."""
    R, v = meas.R_IB, meas.v
    v_B, w_B = _vec([v[0], v[1], v[2]]), _vec([v[3], v[4], v[5]])
    phi, theta = meas.eta[0], meas.eta[1]
    J = euler_rate_jacobian(phi, theta)
    J_dot = euler_rate_jacobian_dot(phi, theta, meas.eta_d[0], meas.eta_d[1])
    dw_B = M.mv(J, _vec([U[1], U[2], U[3]])) + M.mv(J_dot, meas.eta_d)
    # a = a0 + E s, s = (X_dd, Y_dd); Pinocchio's a_lin = R^T a_I - w_B x v_B
    a_lin0 = M.mv(M.T(R), _vec([0.0, 0.0, U[0]])) - M.cross(w_B, v_B)
    a0 = _vec([a_lin0[0], a_lin0[1], a_lin0[2], dw_B[0], dw_B[1], dw_B[2], U[4], U[5]])
    Mq, h0 = mass_bias(meas.q, meas.v, a0)  # h0 = M a0 + b (the RNEA, cheaper than M a0 + b)
    ME = [sum(Mq[i, k] * R[j, k] for k in range(3)) for i in range(2) for j in range(2)]
    det = ME[0] * ME[3] - ME[1] * ME[2]
    sx = (-h0[0] * ME[3] + h0[1] * ME[1]) / det
    sy = (-h0[1] * ME[0] + h0[0] * ME[2]) / det
    h = h0 + M.mv(Mq, _vec([R[0, 0] * sx + R[1, 0] * sy, R[0, 1] * sx + R[1, 1] * sy,
                            R[0, 2] * sx + R[1, 2] * sy, 0, 0, 0, 0, 0]))
    tau_joint = _vec([h[6] + p.b1 * v[6], h[7] + p.b2 * v[7]])  # friction compensated
    return h[2], _vec([h[3], h[4], h[5]]), tau_joint, w_B


def rotor_speeds(p: Params, T, Ta0, rates) -> tuple:
    """Eq. (55) with the rotor gyro (Ir Omega) moved to the right: (W (4) rad/s, W^2 (4)).

    ``Ta = Ta0 - gyro(rates, Omega(W))``, gyro = (-Ir q Omega, Ir p Omega, 0) (eqs. 45-46),
    closed by :data:`GYRO_PASSES` fixed-point passes from Omega = 0.  Negative W_j^2 (an
    infeasible wrench) give W_j = 0.
    """
    G_inv = np.linalg.inv(mixer_matrix(p))
    Omega = 0.0 * T
    for _ in range(GYRO_PASSES):
        wrench = [T, Ta0[0] + p.Ir * rates[1] * Omega, Ta0[1] - p.Ir * rates[0] * Omega, Ta0[2]]
        W2 = [sum(G_inv[j, k] * wrench[k] for k in range(4)) for j in range(4)]
        W = [M.sqrt(_fmax(w2, 0.0)) for w2 in W2]
        Omega = sum(s * w for s, w in zip(GYRO_SIGNS, W))
    return _vec(W), _vec(W2)


def predict_half_period(cfg: ControllerConfig, q, v, v_prev, integrate):
    """State (q, v) predicted ``cfg.lead`` seconds ahead, for the zero-order hold.

    Rotor speeds are held over each control period, so a command computed from the state at
    the period's start acts, on average, half a period late; over a motion that delay
    accumulates in the open-loop X/Y channels (their error is O(period)).  The prediction
    ``q (+) v lead``, ``v + a lead`` uses the mean acceleration of the last period,
    ``a = (v - v_prev) / period`` (``v_prev`` the velocity one period earlier), and
    ``integrate(q, dq)`` the free-flyer integration of the backend.
    """
    if not cfg.hold_lead:
        return q, v
    a_est = (v - v_prev) / cfg.period
    return integrate(q, v * cfg.lead), v + a_est * cfg.lead


def control(p: Params, cfg: ControllerConfig, q, v, xi, r,
            mass_bias: MassBias | None = None) -> dict:
    """One controller evaluation (numpy or CasADi); see the module docstring.

    Returns ``{"W": (4) rad/s, "W2": (4) rad^2/s^2 demanded, "tau_joint": (2) N m,
    "e": (6) errors (m, rad), "tilt_cos": cos(phi) cos(theta)}``.
    ``mass_bias(q, v, a) -> (M, M a + b)`` of the exact model is needed for ``model='exact'``.
    """
    meas = measure(q, v)
    errors, U = pid_laws(p, cfg, meas, xi, r)
    if cfg.model == "paper":
        T, Ta0, tau_joint, rates = _gyro_free_wrench_paper(p, meas, U, r)
    else:
        if mass_bias is None:
            raise ValueError("the exact controller needs mass_bias(q, v, a) -> (M, M a + b)")
        T, Ta0, tau_joint, rates = _gyro_free_wrench_exact(p, meas, U, mass_bias)
    W, W2 = rotor_speeds(p, T, Ta0, rates)
    return {"W": W, "W2": W2, "tau_joint": tau_joint, "e": _vec(errors),
            "tilt_cos": meas.R_IB[2, 2]}


# ----------------------------------------------------------------------------- backends
def pinocchio_mass_bias(model: pin.Model) -> MassBias:
    """(M, M a + b) from pin.crba (symmetrised) and pin.rnea, for numpy states."""
    data = model.createData()

    def mass_bias(q, v, a):
        q, v, a = (np.asarray(x, float) for x in (q, v, a))
        Mq = pin.crba(model, data, q)
        Mq = np.triu(Mq) + np.triu(Mq, 1).T
        return Mq, pin.rnea(model, data, q, v, a)

    return mass_bias


def casadi_mass_bias(p: Params) -> MassBias:
    """(M, M a + b) of :func:`qm_pin.model.dynamics.exact_functions` (equal to Pinocchio's)."""
    from ..model.dynamics import exact_functions

    F = exact_functions(p)
    return lambda q, v, a: (F["M"](q), F["id"](q, v, a))


def controller_function(p: Params, cfg: ControllerConfig) -> ca.Function:
    """CasADi Function (q, v, xi, r) -> (W, W2, tau_joint, e, tilt_cos)."""
    from .reference import N_REF

    q, v, xi, r = ca.SX.sym("q", 9), ca.SX.sym("v", 8), ca.SX.sym("xi", 6), ca.SX.sym("r", N_REF)
    out = control(p, cfg, q, v, xi, r, casadi_mass_bias(p))
    names = ["W", "W2", "tau_joint", "e", "tilt_cos"]
    return ca.Function(f"controller_{cfg.model}", [q, v, xi, r], [out[n] for n in names],
                       ["q", "v", "xi", "r"], names)
