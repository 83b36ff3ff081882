"""Dynamics of the OCP: the foundation's CasADi model driven by rotor thrusts and joint torques.

Controls ``u = (F1, F2, F3, F4, tau1, tau2)``: rotor thrusts (N, along +z_B, "+" layout of
geometry.md) and joint torques (N m).  Generalised force on v (Pinocchio free flyer):

    tau(u) = [0, 0, sum F_j, d (F4 - F2), d (F3 - F1), (Kd / b) sum s_j F_j, tau1, tau2]

(eqs. 48-52 with ``F_j = b W_j^2``; s_j the yaw signs).  No rotor gyroscopic term: with
thrusts as controls the rotor speeds' signs and accelerations are not modelled (the term is
zero at hover, and Crocoddyl's thrusters have none either).  Acceleration
``a = fd(q, v, tau(u))`` is the foundation's ``dynamics.exact_functions(p)["fd"]`` (= pin.aba).

Discrete steps over dt (state x = (q, v), 17):

* ``euler``: semi-implicit, as Crocoddyl's IntegratedActionModelEuler:
  ``v+ = v + a dt``, ``q+ = q (+) v+ dt``.
* ``rk4``: classical Runge-Kutta on the ambient ODE ``p_I' = R_IB v_B``,
  ``quat' = quat * (0, w_B) / 2``, ``th' = dth``, ``v' = a`` (quaternion renormalised).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from qm_pin.actuation import ROTOR_POSITIONS_D, YAW_SIGNS
from qm_pin.dynamics import exact_functions
from qm_pin.params import TABLE_II, Params

from . import lie

NQ, NV, NX, NDX, NU = 9, 8, 17, 16, 6
STEPS = ("euler", "rk4")


def thrust_map(p: Params) -> np.ndarray:
    """8 x 6 matrix S with tau = S u (generalised force from thrusts and joint torques)."""
    S = np.zeros((NV, NU))
    for j, ((rx, ry, _), s) in enumerate(zip(ROTOR_POSITIONS_D, YAW_SIGNS, strict=True)):
        S[2, j] = 1.0                 # thrust along z_B
        S[3, j] = ry * p.d            # moment about x_B of a force (0, 0, F) at (rx d, ry d, 0)
        S[4, j] = -rx * p.d           # moment about y_B
        S[5, j] = s * p.Kd / p.b      # drag torque Kd W^2 = (Kd / b) F
    S[6, 4] = S[7, 5] = 1.0
    return S


def hover_state() -> np.ndarray:
    """x = (q, v) at the origin, level, arm at home, at rest (17)."""
    x = np.zeros(NX)
    x[6] = 1.0
    return x


@lru_cache(maxsize=8)
def hover_controls(p: Params = TABLE_II) -> np.ndarray:
    """Static hover equilibrium u_h = (F_h (4), tau_h (2)) at level attitude, arm at home.

    Solves S u = g(q_h), the generalised gravity (rnea at rest): four thrusts give the force
    along z_B and the three moments (the arm's CoM behind the body needs Ta2 != 0), the joint
    torques hold the arm.
    """
    x_h = hover_state()
    g_h = np.array(exact_functions(p)["b"](x_h[:NQ], np.zeros(NV))).ravel()
    S = thrust_map(p)
    rows = [2, 3, 4, 5]
    F_h = np.linalg.solve(S[rows, :4], g_h[rows])
    return np.concatenate([F_h, g_h[6:8]])


@lru_cache(maxsize=8)
def acceleration_function(p: Params = TABLE_II) -> ca.Function:
    """a(q, v, u) = fd(q, v, S u), m/s^2 and rad/s^2 (SX Function)."""
    q, v, u = ca.SX.sym("q", NQ), ca.SX.sym("v", NV), ca.SX.sym("u", NU)
    tau = ca.mtimes(ca.DM(thrust_map(p)), u)
    a = exact_functions(p)["fd"](q, v, tau)
    return ca.Function("acc", [q, v, u], [a], ["q", "v", "u"], ["a"])


def _euler(p: Params, x, u, dt):
    acc = acceleration_function(p)
    q, v = x[:NQ], x[NQ:]
    v_next = v + acc(q, v, u) * dt
    return ca.vertcat(lie.integrate(q, v_next * dt), v_next)


def _ode(p: Params, x, u):
    acc = acceleration_function(p)
    q, v = x[:NQ], x[NQ:]
    R_IB = lie.quat_to_R(q[3:7])
    quat_dot = 0.5 * lie.quat_multiply(q[3:7], ca.vertcat(v[3:6], 0))
    return ca.vertcat(ca.mtimes(R_IB, v[0:3]), quat_dot, v[6:8], acc(q, v, u))


def _rk4(p: Params, x, u, dt):
    k1 = _ode(p, x, u)
    k2 = _ode(p, x + dt / 2 * k1, u)
    k3 = _ode(p, x + dt / 2 * k2, u)
    k4 = _ode(p, x + dt * k3, u)
    x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    quat = x_next[3:7] / ca.norm_2(x_next[3:7])
    return ca.vertcat(x_next[0:3], quat, x_next[7:])


@lru_cache(maxsize=16)
def step_function(p: Params = TABLE_II, step: str = "euler") -> ca.Function:
    """F(x, u, dt) -> x+: one discrete step of the chosen scheme (SX Function)."""
    if step not in STEPS:
        raise ValueError(f"unknown step '{step}' (choose {', '.join(STEPS)})")
    x, u, dt = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("dt")
    x_next = _euler(p, x, u, dt) if step == "euler" else _rk4(p, x, u, dt)
    return ca.Function(f"F_{step}", [x, u, dt], [x_next], ["x", "u", "dt"], ["x_next"])


@lru_cache(maxsize=16)
def ode_function(p: Params = TABLE_II) -> ca.Function:
    """x' = f(x, u) on the ambient 17-vector (for collocation)."""
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    return ca.Function("ode", [x, u], [_ode(p, x, u)], ["x", "u"], ["xdot"])
