"""Dynamics of the OCP: a vehicle model (:mod:`ocp.vehicle`) driven by its thruster actuation.

Controls ``u = [f (n_thrusters), tau_j (n_joints)]`` (:mod:`ocp.actuation`), generalised force
``tau = S u`` and acceleration ``a = fd(q, v, S u)`` (for the paper's vehicle ``fd`` is the
foundation's ``dynamics.exact_functions(p)["fd"]`` = pin.aba, and S is eqs. 48-52).

Discrete steps over dt (state x = (q, v), nx = nq + nv): semi-implicit Euler or RK4, the one
step function of :func:`ocp.stage.step_function`.

The functions of the paper's vehicle keep their former names and take a ``Params``
(:func:`thrust_map`, :func:`hover_controls`, :func:`step_function`, ...); ``NQ, NV, NX, NDX,
NU`` are that vehicle's sizes, read from it.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from qm_pin.model.params import TABLE_II, Params

from .actuation import ThrusterActuation, paper_actuation
from .stage import STEPS, acceleration, ode_rhs
from .stage import step_function as step_function_of
from .vehicle import Vehicle

__all__ = ["STEPS", "acceleration", "acceleration_function", "discrete_step", "hover",
           "hover_controls", "hover_state", "ode", "ode_function", "step_function",
           "thrust_map"]


# ---------------------------------------------------------------------- any vehicle
def discrete_step(vehicle: Vehicle, act: ThrusterActuation, step: str = "euler") -> ca.Function:
    """F(x, u, dt) -> x+: one discrete step of the chosen scheme
    (:func:`ocp.stage.step_function`)."""
    return step_function_of(vehicle, act, step)


@lru_cache(maxsize=32)
def ode(vehicle: Vehicle, act: ThrusterActuation) -> ca.Function:
    """x' = f(x, u) on the ambient state vector (for collocation)."""
    x, u = ca.SX.sym("x", vehicle.nx), ca.SX.sym("u", act.nu)
    return ca.Function("ode", [x, u], [ode_rhs(vehicle, act, x, u)], ["x", "u"], ["xdot"])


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
