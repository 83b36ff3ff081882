"""The two benchmark problems of the README (canonical reach, demining reach).

Canonical: start at hover at the origin (level, arm at home, at rest); T = 2 s, N = 50
(dt = 0.04 s); the actuation's limits (for the paper's rotors 0 <= F_j <= b W_max^2 = 3.6996
N, |tau_i| <= 0.5 N m);
J = sum_k dt (||F_k - F_h||^2 + 10 ||tau_k||^2 + 0.01 ||v_k||^2)
    + 1e4 ||p_ee(x_N) - p*||^2 + 100 ||v_N||^2,  p* = (0.6, -0.3, 0.4) m,
semi-implicit Euler steps (Crocoddyl's IntegratedActionModelEuler).  Its optimum touches
no bound.

Demining: the end effector reaches a point on the ground (z = 0, the floor, 1 m below the
start) while the body stays at least 0.24 m above it (the arm is 0.25 m long, so the body
must not descend freely), with tighter thrust limits (1.0 <= F_j <= 1.8 N) and a tilt limit:
several bounds are active at the optimum.
"""

from __future__ import annotations

import math

import numpy as np

from .model import hover_state
from .problem import Bounds, EndEffectorTarget, Problem

CANONICAL_TARGET = (0.6, -0.3, 0.4)
DEMINING_TARGET = (0.5, 0.2, -1.0)
#: Height of the start above the ground in the demining problem (m); the ground is z = -1.
DEMINING_GROUND = -1.0


def canonical(knots: int = 50, horizon: float = 2.0, target=CANONICAL_TARGET,
              step: str = "euler", **changes) -> Problem:
    """The canonical benchmark problem (see module docstring)."""
    return Problem(targets=(EndEffectorTarget(tuple(map(float, target))),),
                   horizon=horizon, knots=knots, step=step, name="canonical", **changes)


def demining(knots: int = 50, horizon: float = 2.0, target=DEMINING_TARGET,
             step: str = "euler", **changes) -> Problem:
    """The demining reach: end effector on a ground point, body kept above it."""
    bounds = Bounds(thrust_min=1.0, thrust_max=1.8, torque_max=0.5,
                    tilt_max=math.radians(30.0),
                    body_floor=DEMINING_GROUND + 0.24, ee_floor=DEMINING_GROUND)
    return Problem(targets=(EndEffectorTarget(tuple(map(float, target))),),
                   horizon=horizon, knots=knots, step=step, bounds=bounds,
                   name="demining", **changes)


#: The problems by name (``qm-pin optimize --problem``): each a function of knots, horizon,
#: target, step and Problem fields (params, vehicle, actuation, ...) that returns the Problem.
PROBLEMS = {"canonical": canonical, "demining": demining}


def start_state() -> np.ndarray:
    return hover_state()
