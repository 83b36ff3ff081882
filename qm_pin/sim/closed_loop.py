"""The whole closed loop (controller + RK4 plant steps) as one compiled CasADi function.

One *control step* evaluates the controller (:func:`qm_pin.sim.controller.control` on the
exact CasADi model) at the sampled state, then holds its commands over ``n_sub`` RK4 plant
steps (:func:`qm_pin.sim.plant.casadi_step`).  ``Function.mapaccum`` chains ``chunk`` control
steps; the result is compiled (:mod:`qm_pin.compile`) and called chunk by chunk, so the
caller can check for divergence and report progress between chunks.

State vector ``x = [q (9), v (8), xi (6), W_m (0 or 4), v_prev (8)]`` (``v_prev``: the
velocity one control period earlier, for the controller's hold prediction); per plant step a record
``[q, v (state at its start), W applied (4), tau_joint (2), cos(phi)cos(theta), min W^2,
max W_cmd]`` (see :data:`RECORD`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca

from ..aba import aba_function
from ..params import Params
from ..robot import load_robot
from ..compile import compiled
from .controller import ControllerConfig, casadi_mass_bias, control, predict_half_period
from .plant import PlantConfig, applied_speeds, casadi_step, integrate_casadi
from .reference import N_REF

#: gcc flags of the closed loop: -march=native is safe on generated CasADi C (no Pinocchio
#: headers) and, with -O3, ~20 % faster than -O2 here; the cache key includes the CPU.
COMPILE_FLAGS = ("-O3", "-march=native")

#: Record fields of one plant step and their widths.
RECORD = (("q", 9), ("v", 8), ("rotor_speed", 4), ("joint_torque", 2), ("tilt_cos", 1),
          ("W2_min", 1), ("W_cmd_max", 1))
RECORD_SIZE = sum(n for _, n in RECORD)


@dataclass(frozen=True)
class LoopSpec:
    """Everything the compiled loop depends on (hashable: functions are memoised on it)."""

    params: Params
    controller: ControllerConfig
    plant: PlantConfig
    dt: float
    n_sub: int
    chunk: int


def state_size(plant: PlantConfig) -> int:
    return 9 + 8 + 6 + plant.n_motor + 8


def control_step(spec: LoopSpec) -> ca.Function:
    """``(x, r) -> (x_next, records (n_sub * RECORD_SIZE))`` of one control period."""
    p, n_m = spec.params, spec.plant.n_motor
    x = ca.SX.sym("x", state_size(spec.plant))
    r = ca.SX.sym("r", N_REF)
    q, v, xi, W_m = x[0:9], x[9:17], x[17:23], x[23:23 + n_m]
    v_prev = x[23 + n_m:31 + n_m]
    q_c, v_c = predict_half_period(spec.controller, q, v, v_prev, integrate_casadi)
    u = control(p, spec.controller, q_c, v_c, xi, r, casadi_mass_bias(p))
    v_start = v
    fd = plant_forward_dynamics(p)
    W_app = applied_speeds(p, spec.plant, u["W"])
    records = []
    for _ in range(spec.n_sub):
        W_rec = W_m if n_m else W_app
        records += [q, v, W_rec, u["tau_joint"], u["tilt_cos"], ca.mmin(u["W2"]),
                    ca.mmax(u["W"])]
        q, v, W_m = casadi_step(p, spec.plant, fd, q, v, W_m, u["W"], u["tau_joint"], spec.dt)
    xi_next = xi + spec.controller.period * u["e"]
    out = ca.cse(ca.vertcat(q, v, xi_next, W_m, v_start, *records))
    nx = state_size(spec.plant)
    return ca.Function("qm_control_step", [x, r], [out[:nx], out[nx:]], ["x", "r"],
                       ["x_next", "records"])


@lru_cache(maxsize=8)
def plant_forward_dynamics(p: Params) -> ca.Function:
    """``(q, v, tau) -> a`` of the plant in CasADi: Pinocchio's ABA on the URDF model
    (:mod:`qm_pin.aba`, equal to ``pin.aba`` to round-off and ~30 % cheaper than
    ``exact_functions(p)["fd"]``, which it matches to ~1e-12)."""
    return aba_function(load_robot(p).model)


@lru_cache(maxsize=8)
def rollout_function(spec: LoopSpec, native: bool = True) -> ca.Function:
    """``(x0, R (N_REF x chunk)) -> (X (nx x chunk), records (.. x chunk))``, compiled."""
    f = control_step(spec).mapaccum("qm_closed_loop", spec.chunk)
    return compiled(f, key="sim", flags=COMPILE_FLAGS, fallback=True) if native else f
