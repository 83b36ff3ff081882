"""The whole closed loop (controller + RK4 plant steps) as one compiled CasADi function.

One *control step* evaluates the controller (:func:`qm_pin.sim.controller.control` on its
own nominal model, ``LoopSpec.params``) at the sampled state, then holds its commands over
``n_sub`` RK4 plant steps (:func:`qm_pin.sim.plant.runtime_step`).  The plant -- its masses,
inertias, lengths, rotor constants, gravity, an end-effector payload, motor lag and
saturation -- is a runtime input ``theta`` (:data:`qm_pin.sim.layout.PLANT`), and so are the
controller's PID gains ``k`` (:data:`qm_pin.sim.layout.GAINS`), so one compiled function
serves every perturbed plant and every gain set (``spec.controller.gains`` is not compiled
in: it is the default of the ``k`` input, see :func:`gain_inputs`).  ``Function.mapaccum``
chains ``chunk`` control steps; the result is compiled (:mod:`qm_pin.infra.compile`) and called
chunk by chunk (:mod:`qm_pin.sim.engines`), so the caller can check for divergence between chunks.

State ``x`` (:data:`qm_pin.sim.layout.STATE`) ``= [q (9), v (8), xi (6), W_m (4), v_prev (8)]``
(``v_prev``: the velocity one control period earlier, for the controller's hold prediction);
per plant step a record (:data:`qm_pin.sim.layout.RECORD`) ``[q, v (state at its start),
W applied (4), tau_joint (2), cos(phi)cos(theta), min W^2, max W_cmd]``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from ..infra.compile import compiled, compiled_library, named_mapaccum
from ..model.params import PID, TABLE_III, Gains, Params
from .controller import ControllerConfig, casadi_mass_bias, control, predict_half_period
from .layout import GAIN_CHANNELS, GAINS, PLANT, RECORD as RECORD_LAYOUT, STATE
from .plant import integrate_casadi, runtime_applied_speeds, runtime_step
from .reference import N_REF

#: gcc flags of the closed loop: -march=native is safe on generated CasADi C (no Pinocchio
#: headers) and, with -O3, ~20 % faster than -O2 here; the cache key includes the CPU.
COMPILE_FLAGS = ("-O3", "-march=native")

#: Record fields of one plant step and their widths (:data:`qm_pin.sim.layout.RECORD`).
RECORD = RECORD_LAYOUT.parts
RECORD_SIZE = RECORD_LAYOUT.size
#: Name of the compiled chunk function (its C symbol).
ROLLOUT_NAME = "qm_closed_loop"


@dataclass(frozen=True)
class LoopSpec:
    """Everything the compiled loop depends on (hashable: functions are memoised on it).

    ``params`` is the controller's nominal model; the plant is a runtime input.
    """

    params: Params
    controller: ControllerConfig
    dt: float
    n_sub: int
    chunk: int


def state_size() -> int:
    return STATE.size


def gain_inputs(gains: Gains) -> np.ndarray:
    """The GAINS input vector of a :class:`qm_pin.model.params.Gains`."""
    return GAINS.pack(**{f"{c}_{k}": getattr(getattr(gains, c), k) for c in GAIN_CHANNELS
                         for k in ("Kp", "Kd", "Ki")})


def symbolic_gains(k) -> Gains:
    """A :class:`Gains` whose entries are the parts of the GAINS vector ``k``."""
    return Gains(**{c: PID(*(GAINS.part(k, f"{c}_{n}") for n in ("Kp", "Kd", "Ki")))
                    for c in GAIN_CHANNELS})


def structural(spec: LoopSpec) -> LoopSpec:
    """``spec`` with the gains set to Table III: what the compiled function depends on."""
    return replace(spec, controller=replace(spec.controller, gains=TABLE_III))


def control_step(spec: LoopSpec) -> ca.Function:
    """``(x, r, theta, k) -> (x_next, records (n_sub * RECORD_SIZE))`` of one control period
    (``k``: the gains, GAINS layout; ``spec.controller.gains`` is not used)."""
    p = spec.params
    x = ca.SX.sym("x", STATE.size)
    r = ca.SX.sym("r", N_REF)
    theta = ca.SX.sym("theta", PLANT.size)
    k = ca.SX.sym("k", GAINS.size)
    ctrl = replace(spec.controller, gains=symbolic_gains(k))
    s = STATE.unpack(x)
    q, v, xi, W_m = s["q"], s["v"], s["xi"], s["W_m"]
    q_c, v_c = predict_half_period(ctrl, q, v, s["v_prev"], integrate_casadi)
    u = control(p, ctrl, q_c, v_c, xi, r, casadi_mass_bias(p))
    v_start = v
    lag_on = PLANT.part(theta, "lag_on")
    W_app = runtime_applied_speeds(theta, u["W"])
    records = []
    for _ in range(spec.n_sub):
        records.append(RECORD_LAYOUT.pack(
            q=q, v=v, rotor_speed=ca.if_else(lag_on, W_m, W_app), joint_torque=u["tau_joint"],
            tilt_cos=u["tilt_cos"], W2_min=ca.mmin(u["W2"]), W_cmd_max=ca.mmax(u["W"])))
        q, v, W_m = runtime_step(theta, q, v, W_m, u["W"], u["tau_joint"], spec.dt)
    xi_next = xi + ctrl.period * u["e"]
    x_next = STATE.pack(q=q, v=v, xi=xi_next, W_m=W_m, v_prev=v_start)
    out = ca.cse(ca.vertcat(x_next, *records))
    return ca.Function("qm_control_step", [x, r, theta, k],
                       [ca.densify(out[:STATE.size]), ca.densify(out[STATE.size:])],
                       ["x", "r", "theta", "k"], ["x_next", "records"])


def chunk_function(spec: LoopSpec) -> ca.Function:
    """``(x0, R (N_REF x chunk), Theta (PLANT.size x chunk), K (GAINS.size x chunk)) ->
    (X (nx x chunk), records)``, not compiled (CasADi's virtual machine)."""
    return _chunk_function(structural(spec))


@lru_cache(maxsize=8)
def _chunk_function(spec: LoopSpec) -> ca.Function:
    return named_mapaccum(control_step(spec), ROLLOUT_NAME, spec.chunk)


def rollout_function(spec: LoopSpec, native: bool = True) -> ca.Function:
    """:func:`chunk_function`, compiled (or not, with ``native=False``)."""
    return _rollout_function(structural(spec), native)


@lru_cache(maxsize=8)
def _rollout_function(spec: LoopSpec, native: bool) -> ca.Function:
    f = chunk_function(spec)
    return compiled(f, key="sim", flags=COMPILE_FLAGS, fallback=True) if native else f


def rollout_library(spec: LoopSpec, force: bool = False):
    """Path of the compiled shared library of :func:`chunk_function` (built once, cached on
    disk; the same for every gain set); raises QmPinError without a C compiler.
    ``force``: rebuild it (a library that passed its check but did not load)."""
    if force:
        _rollout_library.cache_clear()
        return compiled_library(chunk_function(structural(spec)), key="sim",
                                flags=COMPILE_FLAGS, force=True)
    return _rollout_library(structural(spec))


@lru_cache(maxsize=8)
def _rollout_library(spec: LoopSpec):
    return compiled_library(chunk_function(spec), key="sim", flags=COMPILE_FLAGS)
