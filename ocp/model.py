"""Dynamics of the OCP: a vehicle model (:mod:`ocp.vehicle`) driven by its thruster actuation.

Controls ``u = [f (n_thrusters), tau_j (n_joints)]`` (:mod:`ocp.actuation`), generalised force
``tau = S u`` and acceleration ``a = fd(q, v, S u)`` (for the paper's vehicle ``fd`` is the
foundation's ``dynamics.exact_functions(p)["fd"]`` = pin.aba, and S is eqs. 48-52).

Discrete steps over dt (state x = (q, v), nx = nq + nv):

* ``euler``: semi-implicit, as Crocoddyl's IntegratedActionModelEuler:
  ``v+ = v + a dt``, ``q+ = q (+) v+ dt``.
* ``rk4``: classical Runge-Kutta on the ambient ODE ``p_I' = R_IB v_B``,
  ``quat' = quat * (0, w_B) / 2``, ``th' = dth``, ``v' = a`` (quaternion renormalised).

The functions of the paper's vehicle keep their former names and take a ``Params``
(:func:`thrust_map`, :func:`hover_controls`, :func:`step_function`, ...); ``NQ, NV, NX, NDX,
NU`` are that vehicle's sizes, read from it.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from qm_pin.params import TABLE_II, Params

from .actuation import ThrusterActuation, paper_actuation
from .vehicle import Vehicle

STEPS = ("euler", "rk4")


# ---------------------------------------------------------------------- any vehicle
@lru_cache(maxsize=32)
def acceleration(vehicle: Vehicle, act: ThrusterActuation) -> ca.Function:
    """a(q, v, u) = fd(q, v, S u), m/s^2 and rad/s^2 (SX Function)."""
    if act.nv != vehicle.nv:
        from .actuation import ActuationError

        raise ActuationError(f"the actuation drives {act.n_joints} joints, the vehicle "
                             f"'{vehicle.name}' has {vehicle.n_joints}")
    q, v, u = ca.SX.sym("q", vehicle.nq), ca.SX.sym("v", vehicle.nv), ca.SX.sym("u", act.nu)
    a = vehicle.fd(q, v, ca.mtimes(ca.DM(act.matrix), u))
    return ca.Function("acc", [q, v, u], [a], ["q", "v", "u"], ["a"])


def _ode(vehicle: Vehicle, act: ThrusterActuation, x, u):
    q, v = x[:vehicle.nq], x[vehicle.nq:]
    return ca.vertcat(vehicle.configuration_rate(q, v), acceleration(vehicle, act)(q, v, u))


def _euler(vehicle: Vehicle, act: ThrusterActuation, x, u, dt):
    q, v = x[:vehicle.nq], x[vehicle.nq:]
    v_next = v + acceleration(vehicle, act)(q, v, u) * dt
    return ca.vertcat(vehicle.integrate(q, v_next * dt), v_next)


def _rk4(vehicle: Vehicle, act: ThrusterActuation, x, u, dt):
    k1 = _ode(vehicle, act, x, u)
    k2 = _ode(vehicle, act, x + dt / 2 * k1, u)
    k3 = _ode(vehicle, act, x + dt / 2 * k2, u)
    k4 = _ode(vehicle, act, x + dt * k3, u)
    x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    from .lie import normalize

    return ca.vertcat(normalize(x_next[:vehicle.nq]), x_next[vehicle.nq:])


@lru_cache(maxsize=32)
def discrete_step(vehicle: Vehicle, act: ThrusterActuation, step: str = "euler") -> ca.Function:
    """F(x, u, dt) -> x+: one discrete step of the chosen scheme (SX Function)."""
    if step not in STEPS:
        raise ValueError(f"unknown step '{step}' (choose {', '.join(STEPS)})")
    x, u, dt = ca.SX.sym("x", vehicle.nx), ca.SX.sym("u", act.nu), ca.SX.sym("dt")
    x_next = (_euler if step == "euler" else _rk4)(vehicle, act, x, u, dt)
    return ca.Function(f"F_{step}", [x, u, dt], [x_next], ["x", "u", "dt"], ["x_next"])


@lru_cache(maxsize=32)
def ode(vehicle: Vehicle, act: ThrusterActuation) -> ca.Function:
    """x' = f(x, u) on the ambient state vector (for collocation)."""
    x, u = ca.SX.sym("x", vehicle.nx), ca.SX.sym("u", act.nu)
    return ca.Function("ode", [x, u], [_ode(vehicle, act, x, u)], ["x", "u"], ["xdot"])


@lru_cache(maxsize=32)
def hover(vehicle: Vehicle, act: ThrusterActuation) -> np.ndarray:
    """Static hover equilibrium u_h at the vehicle's start (S u_h = g(q0), least-norm f)."""
    return act.hover(vehicle.gravity(np.asarray(vehicle.q0)))


# ---------------------------------------------------------------------- the paper's vehicle
def _paper(p: Params) -> tuple[Vehicle, ThrusterActuation]:
    return Vehicle.from_params(p), paper_actuation(p)


def thrust_map(p: Params) -> np.ndarray:
    """S (nv x nu) of the paper's vehicle: tau = S u (eqs. 48-52)."""
    return paper_actuation(p).matrix


def hover_state(p: Params = TABLE_II) -> np.ndarray:
    """x = (q, v) of the paper's vehicle at the origin, level, arm at home, at rest."""
    return Vehicle.from_params(p).neutral_state()


def hover_controls(p: Params = TABLE_II) -> np.ndarray:
    """Static hover equilibrium u_h = (F_h, tau_h) of the paper's vehicle, level, arm home.

    Solves S u = g(q_h), the generalised gravity (rnea at rest): four thrusts give the force
    along z_B and the three moments (the arm's CoM behind the body needs Ta2 != 0), the joint
    torques hold the arm.
    """
    return hover(*_paper(p))


def acceleration_function(p: Params = TABLE_II) -> ca.Function:
    """a(q, v, u) of the paper's vehicle."""
    return acceleration(*_paper(p))


def step_function(p: Params = TABLE_II, step: str = "euler") -> ca.Function:
    """F(x, u, dt) -> x+ of the paper's vehicle."""
    return discrete_step(*_paper(p), step)


def ode_function(p: Params = TABLE_II) -> ca.Function:
    """x' = f(x, u) of the paper's vehicle."""
    return ode(*_paper(p))


def __getattr__(name: str) -> int:
    """NQ, NV, NX, NDX, NU: the sizes of the paper's vehicle (read from it, not typed)."""
    sizes = {"NQ": "nq", "NV": "nv", "NX": "nx", "NDX": "ndx"}
    if name in sizes:
        return getattr(Vehicle.from_params(TABLE_II), sizes[name])
    if name == "NU":
        return paper_actuation(TABLE_II).nu
    raise AttributeError(f"module 'ocp.model' has no attribute '{name}'")
