"""Desired attitude phi_d, theta_d from the nonholonomic constraints (eqs. 56-57), exactly.

The rotors push along z_B only, so the specific force the quadrotor needs,

    u_I = a_I - F_mq_I / m + g e_z                         (eqs. 42-44, F_mq divided by m)

(a_I the desired acceleration of the body CoM in I, F_mq_I the arm's force on the
quadrotor, m the quadrotor's mass), must lie along R_IB e_z.  With psi given this fixes

    sin(phi)   = (u_x sin(psi) - u_y cos(psi)) / |u|           (eq. 56)
    tan(theta) = (u_x cos(psi) + u_y sin(psi)) / u_z           (eq. 57).

F_mq depends on the attitude and its first two derivatives (through the body rates and
accelerations that move the arm), so the constraint is a differential one.  It is solved
by fixed-point iteration on the reference: iteration 0 evaluates F_mq with phi = theta = 0,
iteration k with phi_d, theta_d of iteration k-1 and their exact time derivatives.

Time derivatives are exact: every quantity is a CasADi expression of the *jets* of the six
quintic channels (their derivatives of order 0..5) and ``d/dt`` is the directional
derivative along the jet shift (d/dt c^(k) = c^(k+1), c^(6) = 0 for a quintic).  No
finite differences.  Model: ``exact`` (the body-rate Newton-Euler model that equals
Pinocchio) or ``paper`` (the paper's small-angle wrench, Euler rates taken as body rates).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from ..model import _math as M
from ..model import newton_euler as NE
from ..model.kinematics import R_IB_from_euler, euler_rate_jacobian, euler_rate_jacobian_dot
from ..model.params import TABLE_III, Gains, Params
from .trajectory import CHANNELS, MAX_ORDER, Reference

#: Layout of a reference sample: 8 coordinates x [value, 1st, 2nd derivative], then F_mq/m.
COORDS = ("x", "y", "z", "phi", "theta", "psi", "th1", "th2")
N_REF = 3 * len(COORDS) + 3
#: Default fixed-point iterations of the attitude constraint (see module docstring).
ITERATIONS = 2
#: Default duration (s) of the pulse that replaces each attitude-rate jump (add_rate_jumps).
RATE_JUMP_WINDOW = 0.02
#: Default duration (s) of the attitude bump that cancels the arm's kick (add_rate_jumps).
KICK_TIME = 0.2


def ref_index(coord: str, order: int = 0) -> int:
    """Index of ``d^order coord / dt^order`` in a reference sample."""
    return 3 * COORDS.index(coord) + order


def attitude_from_constraints(a_I, F_over_m_I, psi, g: float):
    """(phi, theta) from eqs. (56)-(57), force divided by the quadrotor mass (rad).

    Works on numpy numbers and CasADi symbols.
    """
    ux = a_I[0] - F_over_m_I[0]
    uy = a_I[1] - F_over_m_I[1]
    uz = a_I[2] + g - F_over_m_I[2]
    norm = M.sqrt(ux * ux + uy * uy + uz * uz)
    phi = asin((ux * M.sin(psi) - uy * M.cos(psi)) / norm)
    theta = atan2(ux * M.cos(psi) + uy * M.sin(psi), uz)
    return phi, theta


def asin(x):
    return ca.asin(x) if M.is_symbolic(x) else np.arcsin(x)


def atan2(y, x):
    return ca.atan2(y, x) if M.is_symbolic(y, x) else np.arctan2(y, x)


class _Jet:
    """Symbols of the channel jets and the exact time derivative D along them."""

    def __init__(self) -> None:
        n = len(CHANNELS) * (MAX_ORDER + 1)
        self.sym = ca.SX.sym("jet", n)
        self._shift = ca.vertcat(*[
            self.sym[j * (MAX_ORDER + 1) + k + 1] if k < MAX_ORDER else 0.0
            for j in range(len(CHANNELS)) for k in range(MAX_ORDER + 1)])

    def c(self, channel: str, order: int = 0) -> ca.SX:
        return self.sym[CHANNELS.index(channel) * (MAX_ORDER + 1) + order]

    def D(self, expr: ca.SX) -> ca.SX:
        """Total time derivative of ``expr`` (a function of the jets)."""
        return ca.jtimes(expr, self.sym, self._shift)


def _interaction_force_over_m(p: Params, model: str, jet: _Jet, eta, eta_d, eta_dd):
    """F_mq_I / m along the reference for attitude (eta, eta_d, eta_dd) (3 expressions)."""
    a_I = ca.vertcat(*[jet.c(c, 2) for c in ("x", "y", "z")])
    th = [jet.c("th1"), jet.c("th2")]
    dth = [jet.c("th1", 1), jet.c("th2", 1)]
    ddth = [jet.c("th1", 2), jet.c("th2", 2)]
    R_IB = R_IB_from_euler(eta[0], eta[1], eta[2])
    if model == "paper":
        x = ca.vertcat(0, 0, 0, eta, th[0], th[1])
        xd = ca.vertcat(0, 0, 0, eta_d, dth[0], dth[1])
        xdd = ca.vertcat(a_I, eta_dd, ddth[0], ddth[1])
        return NE.interaction_wrench_paper(p, x, xd, xdd)[:3] / p.m
    J = euler_rate_jacobian(eta[0], eta[1])
    w_B = ca.mtimes(J, eta_d)
    dw_B = ca.mtimes(J, eta_dd) + ca.mtimes(euler_rate_jacobian_dot(eta[0], eta[1], eta_d[0],
                                                                     eta_d[1]), eta_d)
    a_B = ca.mtimes(R_IB.T, a_I)
    _, F_mq_B, _ = NE.arm_rnea(p, R_IB, w_B, a_B, dw_B, th, dth, ddth)
    return ca.mtimes(R_IB, F_mq_B) / p.m


def _cse3(phi: ca.SX, theta: ca.SX, F: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Common-subexpression elimination of one iterate (keeps the next D cheap)."""
    out = ca.cse(ca.vertcat(phi, theta, F))
    return out[0], out[1], out[2:5]


@lru_cache(maxsize=8)
def reference_function(p: Params, model: str = "exact",
                       iterations: int = ITERATIONS) -> ca.Function:
    """CasADi Function ``jet (36) -> sample (27)`` (layout :data:`COORDS`, then F_mq_I/m)."""
    if model not in ("exact", "paper"):
        raise ValueError(f"unknown controller model '{model}' (choose 'exact' or 'paper')")
    jet = _Jet()
    a_I = ca.vertcat(*[jet.c(c, 2) for c in ("x", "y", "z")])
    psi = jet.c("psi")
    zero = ca.SX(0.0)
    phi, theta = zero, zero
    F = ca.SX.zeros(3)
    for _ in range(iterations + 1):
        eta = ca.vertcat(phi, theta, psi)
        eta_d = jet.D(eta)
        eta_dd = jet.D(eta_d)
        F = _interaction_force_over_m(p, model, jet, eta, eta_d, eta_dd)
        phi, theta = attitude_from_constraints(a_I, F, psi, p.g)
        phi, theta, F = _cse3(phi, theta, F)
    rows = []
    for coord in COORDS:
        if coord == "phi":
            base = phi
        elif coord == "theta":
            base = theta
        else:
            base = jet.c(coord)
        d1 = jet.D(base)
        rows += [base, d1, jet.D(d1)]
    out = ca.cse(ca.vertcat(*rows, F))
    return ca.Function(f"reference_{model}", [jet.sym], [out], ["jet"], ["sample"])


def sample_reference(p: Params, reference: Reference, t: np.ndarray, model: str = "exact",
                     iterations: int = ITERATIONS, side: str = "right") -> np.ndarray:
    """Reference samples at times ``t``: array ``(len(t), N_REF)`` (SI units, rad).

    ``side`` picks the one-sided limit at the instants where the quintics' jerk jumps.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    jets = reference.jets(t, side).reshape(t.size, -1).T
    f = reference_function(p, model, iterations)
    return np.asarray(f.map(t.size)(jets)).T


def add_rate_jumps(p: Params, reference: Reference, t: np.ndarray, samples: np.ndarray,
                   model: str = "exact", iterations: int = ITERATIONS,
                   window: float = RATE_JUMP_WINDOW, skip_first: bool = False,
                   kick_time: float | None = KICK_TIME,
                   gains: Gains = TABLE_III) -> np.ndarray:
    """Realise the jumps of phi_d_dot, theta_d_dot as short acceleration pulses.

    A quintic's jerk jumps where its motion starts and ends (60 (end - start) / T^3), so the
    attitude that the constraints (56)-(57) demand has a rate that jumps there: its second
    derivative holds a Dirac impulse ``Delta delta(t - t_j)``, ``Delta`` the exact jump
    (right minus left limit of the exact derivatives, not a finite difference).  No rotor
    can deliver it, and dropping it leaves the attitude rate short by ``Delta``, which the
    open-loop X/Y channels integrate into a drift (about ``g Delta / omega^2`` in velocity,
    omega the attitude loop's natural frequency).  Here the impulse is spread over
    ``window`` seconds after ``t_j``: the samples there get ``Delta / window`` added to their
    acceleration and a rate that ramps from the left limit to the right one.  The attitude
    then lags the reference by at most ``Delta window / 2`` and oscillates about it with zero
    mean (no drift).  A pulse over one 1 ms period would need negative thrust in the paper
    scenario (all six channels start together); 20 ms (the default) keeps every rotor
    positive.

    The pulse turns the arm with the body, and the arm's reaction kicks the body: over the
    short pulse the system's momentum is conserved, so the body's velocity changes by
    ``dv_I = -R_IB (dw_B x c_B)``, ``dw_B = J(eta) (dphi_dot, dtheta_dot, 0)`` the jump of
    body rates and ``c_B`` the system's CoM in B (:func:`kick_velocity`).  The quintic
    reference, whose X and Y have no such kick, cannot be tracked through it in open loop;
    with ``kick_time`` set, a smooth attitude bump over ``kick_time`` seconds after the
    pulse tilts the thrust to take the kick back (:func:`_add_kick_compensation`).
    ``skip_first`` leaves a jump at ``t[0]`` alone, for a run that starts on the reference's
    right-hand limit (rates and all), which needs no pulse and gets no kick.

    Returns a copy of ``samples`` (layout :data:`COORDS`); ``t`` is the uniform control grid.
    """
    out = samples.copy()
    if len(t) < 2:
        return out
    period = float(t[1] - t[0])
    n = max(1, int(round(window / period)))
    for t_j in reference.jump_times():
        k0 = int(np.ceil((t_j - t[0]) / period - 1e-9))
        if not 0 <= k0 < len(t) or (skip_first and k0 == 0):
            continue
        left = sample_reference(p, reference, [t_j], model, iterations, "left")[0]
        right = sample_reference(p, reference, [t_j], model, iterations, "right")[0]
        for coord in ("phi", "theta"):
            i1, i2 = ref_index(coord, 1), ref_index(coord, 2)
            delta = right[i1] - left[i1]
            for i, k in enumerate(range(k0, min(k0 + n, len(t)))):
                out[k, i1] -= delta * (1.0 - i / n)
                out[k, i2] += delta / (n * period)
        if kick_time:
            lag = {c: (right[ref_index(c)] - left[ref_index(c)]
                       + (right[ref_index(c, 1)] - left[ref_index(c, 1)]) * n * period / 2)
                   * getattr(gains, c).Kd / getattr(gains, c).Kp for c in ("phi", "theta")}
            _add_kick_compensation(p, out, t, k0, left, right, kick_time, lag)
    return out


def kick_velocity(p: Params, sample: np.ndarray, d_phi_dot: float,
                  d_theta_dot: float) -> np.ndarray:
    """Jump of the body's velocity in I (m/s) when its attitude rates jump at ``sample``.

    Momentum is conserved over the jump: ``m_tot dv + dw x (m_tot c) = 0`` with ``c`` the
    system's CoM relative to the body origin, so ``dv_I = -R_IB (dw_B x c_B)``.
    """
    from ..model.kinematics import com_B

    phi, theta, psi = (sample[ref_index(c)] for c in ("phi", "theta", "psi"))
    R_IB = np.asarray(R_IB_from_euler(phi, theta, psi), dtype=float)
    dw_B = np.asarray(euler_rate_jacobian(phi, theta), dtype=float) @ [d_phi_dot,
                                                                          d_theta_dot, 0.0]
    c_B = np.asarray(com_B(p, sample[ref_index("th1")], sample[ref_index("th2")]), dtype=float)
    return -R_IB @ np.cross(dw_B, c_B)


def _add_kick_compensation(p: Params, out: np.ndarray, t: np.ndarray, k0: int,
                           left: np.ndarray, right: np.ndarray, duration: float,
                           lag: dict[str, float]) -> None:
    """Add to phi_d, theta_d (and their rates and accelerations) the bump
    ``b(s) = A (1 - cos 2 pi s) / duration``, ``s = (t - t_j) / duration``, whose integral
    ``A`` tilts the thrust (acceleration ``g`` per radian, small angles, heading psi) by just
    enough to cancel :func:`kick_velocity` in X and Y, plus ``lag[coord]`` (rad s): the
    integral of the attitude error the loop leaves after the pulse (error ``e0`` right after
    it, then the PD response: ``int e dt = e0 Kd / Kp``), which the open-loop X/Y would
    integrate too."""
    if k0 >= len(t):
        return
    d_rates = [right[ref_index(c, 1)] - left[ref_index(c, 1)] for c in ("phi", "theta")]
    dv = -kick_velocity(p, right, *d_rates)  # velocity to give back, m/s
    psi = right[ref_index("psi")]
    c, s_ = np.cos(psi), np.sin(psi)
    # a_x = g (theta c + phi s), a_y = g (theta s - phi c)  (R_IB e_z at small tilt)
    area = {"theta": (c * dv[0] + s_ * dv[1]) / p.g + lag["theta"],
            "phi": (s_ * dv[0] - c * dv[1]) / p.g + lag["phi"]}
    k1 = min(len(t), k0 + int(round(duration / float(t[1] - t[0]))))
    s = (t[k0:k1] - t[k0]) / duration
    w = 2.0 * np.pi
    for coord, A in area.items():
        out[k0:k1, ref_index(coord)] += A * (1.0 - np.cos(w * s)) / duration
        out[k0:k1, ref_index(coord, 1)] += A * w * np.sin(w * s) / duration ** 2
        out[k0:k1, ref_index(coord, 2)] += A * w * w * np.cos(w * s) / duration ** 3
