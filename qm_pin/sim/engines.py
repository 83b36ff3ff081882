"""Time-stepping loops of the closed loop: compiled CasADi, Pinocchio RK4, Pinocchio adaptive.

Every engine takes the initial state, the reference samples at the control instants and
returns per plant step the records of :data:`qm_pin.sim.closed_loop.RECORD` (state at the
step's start, applied rotor speeds, joint torques, cos(phi)cos(theta), min W^2, max W_cmd),
stopping early when :func:`first_bad_row` finds a bad state.  Wall time covers the loop
alone (not the model build or the compilation).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pinocchio as pin

from ..params import Params
from ..robot import load_robot
from .closed_loop import RECORD_SIZE, LoopSpec, rollout_function
from .controller import ControllerConfig, control, pinocchio_mass_bias, predict_half_period
from .plant import PinocchioPlant, PlantConfig, applied_speeds

Progress = Callable[[float], None]
#: A state entry beyond this (SI units) counts as a blown-up run.
BLOW_UP = 1e6


@dataclass
class Rollout:
    """Records (K x RECORD_SIZE) of the steps taken, their times, and the loop's wall time."""

    t: np.ndarray
    records: np.ndarray
    wall_time_s: float
    bad: str | None = None  #: why the run stopped early, or None


def first_bad_row(records: np.ndarray, tilt_min: float) -> tuple[int, str] | None:
    """Index and reason of the first record with a non-finite state or a near-90 deg tilt."""
    state = records[:, :17]
    finite = np.all(np.abs(state) < BLOW_UP, axis=1)  # False for NaN and inf too
    tilt = records[:, 23]
    bad = ~finite | ~(np.abs(tilt) >= tilt_min)
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    if not finite[k]:
        return k, f"state non-finite or beyond {BLOW_UP:g} (m, rad, m/s, rad/s)"
    return k, f"cos(phi)cos(theta) = {tilt[k]:.3g} below {tilt_min:g} (eq. 59 singular)"


def _truncate(t: np.ndarray, rec: np.ndarray, tilt_min: float, wall: float) -> Rollout:
    found = first_bad_row(rec, tilt_min)
    if found is None:
        return Rollout(t, rec, wall)
    k, why = found
    return Rollout(t[:k], rec[:k], wall, f"{why} at t = {t[k]:.4f} s")


# ----------------------------------------------------------------------------- CasADi
def balanced_chunk(n_ctrl: int, chunk: int) -> int:
    """Steps per call so that ``n_ctrl`` steps take as many calls as with ``chunk`` but the
    last call is nearly full (the compiled loop has a fixed length: padding is wasted work)."""
    calls = max(1, -(-n_ctrl // chunk))
    return max(1, -(-n_ctrl // calls))


def run_casadi(spec: LoopSpec, x0: np.ndarray, R: np.ndarray, tilt_min: float,
               progress: Progress | None = None, native: bool = True) -> Rollout:
    """The compiled closed loop, ``spec.chunk`` control steps per call.

    ``R``: reference samples at the control instants, (N, N_REF).
    """
    F = rollout_function(spec, native)
    n_ctrl, n_sub, chunk = R.shape[0], spec.n_sub, spec.chunk
    x, blocks, wall = np.asarray(x0, float), [], 0.0
    t_ctrl = spec.n_sub * spec.dt
    for start in range(0, n_ctrl, chunk):
        block = R[start:start + chunk]
        pad = chunk - block.shape[0]
        if pad:
            block = np.vstack([block, np.repeat(block[-1:], pad, axis=0)])
        tic = time.perf_counter()
        X, rec = F(x, block.T)
        wall += time.perf_counter() - tic
        rec = np.asarray(rec).T.reshape(chunk * n_sub, RECORD_SIZE)[:(chunk - pad) * n_sub]
        blocks.append(rec)
        x = np.asarray(X)[:, -1]
        if progress:
            progress((start + chunk - pad) * t_ctrl)
        if first_bad_row(rec, tilt_min) is not None:
            break
    rec = np.vstack(blocks)
    return _truncate(np.arange(rec.shape[0]) * spec.dt, rec, tilt_min, wall)


# ----------------------------------------------------------------------------- Pinocchio
def _record(q, v, W, tau_joint, u) -> np.ndarray:
    return np.concatenate([q, v, W, tau_joint, [u["tilt_cos"], np.min(u["W2"]),
                                                 np.max(u["W"])]])


def _pin_controller(p: Params, cfg: ControllerConfig):
    mass_bias = pinocchio_mass_bias(load_robot(p).model)
    return lambda q, v, xi, r: control(p, cfg, q, v, xi, r, mass_bias)


def run_pinocchio(p: Params, ctrl: ControllerConfig, plant_cfg: PlantConfig, dt: float,
                  n_sub: int, x0: np.ndarray, R: np.ndarray, tilt_min: float,
                  progress: Progress | None = None, adaptive_tol: float | None = None
                  ) -> Rollout:
    """Plain Python loop: numpy controller, pin.aba RK4 plant (fixed or adaptive steps).

    With ``adaptive_tol`` each control period is integrated by step-doubling RK4 to that
    local error (max norm of the state difference), and one record is kept per period.
    """
    plant = PinocchioPlant(p, plant_cfg)
    ctrl_fn = _pin_controller(p, ctrl)
    model = load_robot(p).model
    n_m = plant_cfg.n_motor
    q, v = x0[:9].copy(), x0[9:17].copy()
    xi, W_m, v_prev = x0[17:23].copy(), x0[23:23 + n_m].copy(), x0[23 + n_m:].copy()
    rows, times = [], []
    h = dt
    tic = time.perf_counter()
    def integrate(q_, dq):
        return pin.integrate(model, q_, dq)

    for k in range(R.shape[0]):
        q_c, v_c = predict_half_period(ctrl, q, v, v_prev, integrate)
        u = ctrl_fn(q_c, v_c, xi, R[k])
        v_prev = v.copy()
        if adaptive_tol is None:
            for i in range(n_sub):
                W_rec = W_m if plant_cfg.n_motor else plant_applied(plant, u["W"])
                rows.append(_record(q, v, W_rec, u["tau_joint"], u))
                times.append((k * n_sub + i) * dt)
                q, v, W_m = plant.step(q, v, W_m, u["W"], u["tau_joint"], dt)
        else:
            W_rec = W_m if plant_cfg.n_motor else plant_applied(plant, u["W"])
            rows.append(_record(q, v, W_rec, u["tau_joint"], u))
            times.append(k * n_sub * dt)
            q, v, W_m, h = _adaptive_period(plant, q, v, W_m, u, n_sub * dt, h, adaptive_tol)
        xi = xi + ctrl.period * u["e"]
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            rows.append(np.concatenate([q, v, np.full(RECORD_SIZE - 17, np.nan)]))
            times.append(times[-1] + dt)
            break
        if abs(u["tilt_cos"]) < tilt_min:
            break
        if progress and k % 500 == 0:
            progress(k * n_sub * dt)
    wall = time.perf_counter() - tic
    if progress:
        progress(R.shape[0] * n_sub * dt)
    return _truncate(np.array(times), np.array(rows), tilt_min, wall)


def plant_applied(plant: PinocchioPlant, W_cmd: np.ndarray) -> np.ndarray:
    """Rotor speeds the plant applies for the command W_cmd (rad/s)."""
    return applied_speeds(plant.p, plant.cfg, W_cmd)


def _adaptive_period(plant: PinocchioPlant, q, v, W_m, u, T: float, h: float, tol: float):
    """Integrate one control period T with step-doubling RK4; returns the state and next h."""
    t = 0.0
    while t < T - 1e-15:
        h = min(h, T - t)
        q1, v1, W1 = plant.step(q, v, W_m, u["W"], u["tau_joint"], h)
        qa, va, Wa = plant.step(q, v, W_m, u["W"], u["tau_joint"], h / 2)
        q2, v2, W2 = plant.step(qa, va, Wa, u["W"], u["tau_joint"], h / 2)
        err = max(np.max(np.abs(pin.difference(plant.model, q1, q2))),
                  np.max(np.abs(v1 - v2)), np.max(np.abs(W1 - W2), initial=0.0))
        if not np.isfinite(err):
            return q2, v2, W2, h
        if err <= tol or h < 1e-9:
            t += h
            q, v, W_m = q2, v2, W2
        h *= min(2.0, max(0.2, 0.9 * (tol / max(err, 1e-300)) ** 0.2))
    return q, v, W_m, h
