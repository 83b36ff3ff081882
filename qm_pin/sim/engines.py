"""Time-stepping loops of the closed loop: compiled CasADi, Pinocchio RK4, Pinocchio adaptive.

Every engine takes the initial state (:data:`qm_pin.sim.layout.STATE`), the reference
samples at the control instants and returns per plant step the records of
:data:`qm_pin.sim.layout.RECORD` (state at the step's start, applied rotor speeds, joint
torques, cos(phi)cos(theta), min W^2, max W_cmd), stopping early when :func:`first_bad_row`
finds a bad state.  Wall time covers the loop alone (not the model build or the
compilation).

The compiled engine calls the generated C of :func:`qm_pin.sim.closed_loop.chunk_function`
through ``ctypes`` (:class:`CompiledLoop`) on numpy buffers: no conversion to CasADi DM, the
records written in place, and the GIL released during each call, so threads run several
loops at once (:func:`run_casadi_batch`).  Without a C compiler the same function runs on
CasADi's virtual machine (:class:`VmLoop`, same interface and results, slower).
"""

from __future__ import annotations

import ctypes
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pinocchio as pin

from ..infra.compile import compiler, note_no_compiler
from ..infra.errors import QmPinError
from ..model.params import Params
from ..model.robot import load_robot
from .closed_loop import (RECORD_SIZE, ROLLOUT_NAME, LoopSpec, gain_inputs, rollout_function,
                          rollout_library)
from .controller import ControllerConfig, control, pinocchio_mass_bias, predict_half_period
from .layout import GAINS, PLANT, RECORD, STATE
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
    state = records[:, :RECORD.slices["v"].stop]  # q and v
    tilt = records[:, RECORD.index("tilt_cos")]
    if not len(records) or (np.max(state) < BLOW_UP and np.min(state) > -BLOW_UP
                            and np.min(np.abs(tilt)) >= tilt_min):  # fast path (NaN: False)
        return None
    finite = np.all(np.abs(state) < BLOW_UP, axis=1)  # False for NaN and inf too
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


_LIBS: dict[str, ctypes.CDLL] = {}
_LIBS_LOCK = threading.Lock()


class CompiledLoop:
    """The compiled chunk function called through ``ctypes`` on numpy buffers.

    One instance holds one workspace: use one per thread (:func:`run_casadi_batch`).
    """

    def __init__(self, spec: LoopSpec, library: Path) -> None:
        with _LIBS_LOCK:
            lib = _LIBS.get(str(library))
            if lib is None:
                lib = _LIBS[str(library)] = ctypes.CDLL(str(library))
        self._fn = getattr(lib, ROLLOUT_NAME)
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                             ctypes.c_void_p, ctypes.c_int]
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(lib, ROLLOUT_NAME + "_work")(*[ctypes.byref(s) for s in sizes])
        n_arg, n_res, n_iw, n_w = (max(1, s.value) for s in sizes)
        self._arg = (ctypes.c_void_p * n_arg)()
        self._res = (ctypes.c_void_p * n_res)()
        self._iw = np.zeros(n_iw, dtype=np.int64)
        self._w = np.zeros(n_w)
        checkout = getattr(lib, ROLLOUT_NAME + "_checkout")
        checkout.restype = ctypes.c_int
        self._mem = checkout()
        self._library = library
        self._setup(spec)

    def _setup(self, spec: LoopSpec) -> None:
        self.spec = spec
        self._X = np.empty((spec.chunk, STATE.size))
        self._theta: np.ndarray | None = None
        self._gains: np.ndarray | None = None
        self._default_gains = gain_inputs(spec.controller.gains)
        self._rec: np.ndarray | None = None

    def sibling(self) -> "CompiledLoop":
        """A new loop of the same function with its own workspace (for another thread)."""
        return CompiledLoop(self.spec, self._library)

    def _bind(self, x: np.ndarray) -> None:
        """Point the inputs that stay fixed over a run at x0, theta, the gains, X."""
        arg, res = self._arg, self._res
        arg[0], arg[2], res[0] = x.ctypes.data, self._theta.ctypes.data, self._X.ctypes.data
        arg[3] = self._gains.ctypes.data

    def _call(self, block: np.ndarray, rec: np.ndarray) -> None:
        """One chunk: reference ``block`` (chunk, N_REF) -> records into ``rec``, the states
        into ``self._X``, from the state bound by :meth:`_bind`."""
        self._arg[1], self._res[1] = block.ctypes.data, rec.ctypes.data
        if self._fn(self._arg, self._res, self._iw.ctypes.data, self._w.ctypes.data,
                    self._mem):
            raise QmPinError("the compiled closed loop failed")

    def run(self, theta: np.ndarray, x0: np.ndarray, R: np.ndarray, tilt_min: float,
            progress: Progress | None = None, reuse: bool = False,
            gains: np.ndarray | None = None) -> Rollout:
        """The closed loop from ``x0`` (STATE) for the plant ``theta`` (PLANT) over the
        reference samples ``R`` (N, N_REF), ``spec.chunk`` control steps per call;
        ``gains`` (GAINS; default ``spec.controller.gains``).

        Between calls only the last state is checked (finite, below :data:`BLOW_UP`); the
        run is cut at its first bad record (:func:`first_bad_row`) at the end.  ``reuse``:
        write the records into this instance's buffer (valid until the next run).
        """
        spec = self.spec
        n_ctrl, n_sub, chunk = R.shape[0], spec.n_sub, spec.chunk
        n_calls = -(-n_ctrl // chunk)
        tic = time.perf_counter()
        R = np.ascontiguousarray(R, dtype=float)
        tail = None
        if n_ctrl % chunk:  # the last call runs a padded copy of the last block
            tail = np.empty((chunk, R.shape[1]))
            start = (n_calls - 1) * chunk
            tail[:n_ctrl - start] = R[start:]
            tail[n_ctrl - start:] = R[-1]
        theta = _plant_vector(theta)
        if self._theta is None or not np.array_equal(self._theta[0], theta):
            self._theta = np.ascontiguousarray(np.broadcast_to(theta, (chunk, PLANT.size)))
        gains = self._default_gains if gains is None else _gain_vector(gains)
        if self._gains is None or not np.array_equal(self._gains[0], gains):
            self._gains = np.ascontiguousarray(np.broadcast_to(gains, (chunk, GAINS.size)))
        n_rec = n_calls * chunk * n_sub
        if reuse:
            if self._rec is None or self._rec.shape[0] < n_rec:
                self._rec = np.empty((n_rec, RECORD_SIZE))
            rec = self._rec
        else:
            rec = np.empty((n_rec, RECORD_SIZE))
        X = self._X
        x = np.array(_state_vector(x0), dtype=float)
        t_ctrl = n_sub * spec.dt
        self._bind(x)
        done = 0
        for call in range(n_calls):
            start = call * chunk
            block = tail if (tail is not None and call == n_calls - 1) \
                else R[start:start + chunk]
            self._call(block, rec[start * n_sub:(start + chunk) * n_sub])
            x[:] = X[-1]
            done = min(n_ctrl, start + chunk)
            if progress:
                progress(done * t_ctrl)
            if not np.max(np.abs(x)) < BLOW_UP:  # also stops on NaN
                break
        rec = rec[:done * n_sub]
        out = _truncate(np.arange(rec.shape[0]) * spec.dt, rec, tilt_min, 0.0)
        out.wall_time_s = time.perf_counter() - tic
        return out


class VmLoop(CompiledLoop):
    """:class:`CompiledLoop`'s runs on CasADi's virtual machine (no C compiler): the same
    chunk function, evaluated in place on the same numpy buffers (``Function.buffer``), so
    the same records up to rounding.  One instance per thread, as a CompiledLoop."""

    def __init__(self, spec: LoopSpec) -> None:
        self._f = rollout_function(spec, native=False)
        self._buf, self._eval = self._f.buffer()
        self._setup(spec)

    def sibling(self) -> "VmLoop":
        return VmLoop(self.spec)

    def _bind(self, x: np.ndarray) -> None:
        self._views = [memoryview(x), memoryview(self._theta), memoryview(self._gains),
                       memoryview(self._X)]
        self._buf.set_arg(0, self._views[0])
        self._buf.set_arg(2, self._views[1])
        self._buf.set_arg(3, self._views[2])
        self._buf.set_res(0, self._views[3])

    def _call(self, block: np.ndarray, rec: np.ndarray) -> None:
        views = memoryview(block), memoryview(rec)   # kept alive until the call returns
        self._buf.set_arg(1, views[0])
        self._buf.set_res(1, views[1])
        self._eval()


def _layout_vector(name: str, value, layout) -> np.ndarray:
    """``value`` as a float vector of ``layout``'s size (ValueError naming it otherwise)."""
    value = np.asarray(value, dtype=float)
    if value.shape != (layout.size,):
        raise ValueError(f"{name} must be a {layout.name.upper()} vector of {layout.size}, "
                         f"got {value.shape}")
    return value


def _plant_vector(theta) -> np.ndarray:
    return _layout_vector("theta", theta, PLANT)


def _gain_vector(k) -> np.ndarray:
    return _layout_vector("gains", k, GAINS)


def _state_vector(x0) -> np.ndarray:
    return _layout_vector("x0", x0, STATE)


def compiled_loop(spec: LoopSpec) -> CompiledLoop | None:
    """A :class:`CompiledLoop` of ``spec`` (library built or loaded), None without a C
    compiler or a usable library (:func:`qm_pin.infra.compile.note_no_compiler` says the
    former)."""
    if compiler() is None:
        note_no_compiler()
        return None
    for attempt in range(2):
        try:
            return CompiledLoop(spec, rollout_library(spec, force=attempt > 0))
        except QmPinError:
            return None
        except OSError:  # verified against its stamp, yet not loadable: rebuild once
            continue
    return None


def loop_for(spec: LoopSpec) -> CompiledLoop:
    """:func:`compiled_loop` of ``spec``, else a :class:`VmLoop` (same interface, slower)."""
    loop = compiled_loop(spec)
    return VmLoop(spec) if loop is None else loop


def run_casadi(spec: LoopSpec, theta: np.ndarray, x0: np.ndarray, R: np.ndarray,
               tilt_min: float, progress: Progress | None = None,
               native: bool = True) -> Rollout:
    """The compiled closed loop for the plant ``theta`` (:func:`qm_pin.sim.plant.plant_inputs`)
    and the gains ``spec.controller.gains`` (a runtime input: no compile per gain set).

    ``R``: reference samples at the control instants, (N, N_REF).  ``native=False`` (or no
    C compiler): the same function on CasADi's virtual machine.
    """
    loop = compiled_loop(spec) if native else None
    if loop is not None:
        return loop.run(theta, x0, R, tilt_min, progress)
    return _run_casadi_vm(spec, _plant_vector(theta), _state_vector(x0), R, tilt_min, progress,
                          gain_inputs(spec.controller.gains))


def _run_casadi_vm(spec: LoopSpec, theta, x0, R, tilt_min, progress, gains) -> Rollout:
    F = rollout_function(spec, native=False)
    n_ctrl, n_sub, chunk = R.shape[0], spec.n_sub, spec.chunk
    x, blocks = np.asarray(x0, float), []
    t_ctrl = spec.n_sub * spec.dt
    tic = time.perf_counter()
    for start in range(0, n_ctrl, chunk):
        block = R[start:start + chunk]
        pad = chunk - block.shape[0]
        if pad:
            block = np.vstack([block, np.repeat(block[-1:], pad, axis=0)])
        X, rec = F(x, block.T, theta, gains)
        rec = np.asarray(rec).T.reshape(chunk * n_sub, RECORD_SIZE)[:(chunk - pad) * n_sub]
        blocks.append(rec)
        x = np.asarray(X)[:, -1]
        if progress:
            progress((start + chunk - pad) * t_ctrl)
        if first_bad_row(rec, tilt_min) is not None:
            break
    wall = time.perf_counter() - tic
    rec = np.vstack(blocks)
    return _truncate(np.arange(rec.shape[0]) * spec.dt, rec, tilt_min, wall)


def run_casadi_batch(spec: LoopSpec, thetas: Sequence[np.ndarray], x0s: Sequence[np.ndarray],
                     R, tilt_min: float, threads: int = 0,
                     reduce: Callable[[int, Rollout], object] | None = None,
                     gains: Sequence[np.ndarray] | None = None) -> list:
    """Many runs of the compiled loop, ``threads`` at once (0: one per CPU core).

    Run ``i`` has plant ``thetas[i]``, initial state ``x0s[i]``, gains ``gains[i]`` (GAINS;
    default ``spec.controller.gains``) and the reference ``R`` (an (N, N_REF) array, or a
    sequence of them, one per run).
    ``reduce(i, rollout)`` (run in the worker thread, e.g. to compute metrics and drop the
    records) gives the returned items; default: the rollouts themselves.
    """
    import os

    if len(thetas) != len(x0s):
        raise ValueError(f"{len(thetas)} plants but {len(x0s)} initial states")
    loop0 = loop_for(spec)
    n_threads = threads if threads > 0 else (os.cpu_count() or 1)
    n_threads = max(1, min(n_threads, len(thetas)))
    local = threading.local()
    new_loop = loop0.sibling

    def one(i: int):
        loop = getattr(local, "loop", None)
        if loop is None:
            loop = local.loop = new_loop()
        R_i = R if isinstance(R, np.ndarray) else R[i]
        k_i = None if gains is None else gains[i]
        if reduce is None:
            return loop.run(thetas[i], x0s[i], R_i, tilt_min, gains=k_i)
        return reduce(i, loop.run(thetas[i], x0s[i], R_i, tilt_min, reuse=True, gains=k_i))

    if n_threads == 1:
        return [one(i) for i in range(len(thetas))]
    with ThreadPoolExecutor(n_threads) as pool:
        return list(pool.map(one, range(len(thetas))))


# ----------------------------------------------------------------------------- Pinocchio
def _record(q, v, W, tau_joint, u) -> np.ndarray:
    return np.concatenate([q, v, W, tau_joint, [u["tilt_cos"], np.min(u["W2"]),
                                                 np.max(u["W"])]])


def _pin_controller(p: Params, cfg: ControllerConfig):
    mass_bias = pinocchio_mass_bias(load_robot(p).model)
    return lambda q, v, xi, r: control(p, cfg, q, v, xi, r, mass_bias)


def run_pinocchio(p: Params, ctrl: ControllerConfig, plant_cfg: PlantConfig, dt: float,
                  n_sub: int, x0: np.ndarray, R: np.ndarray, tilt_min: float,
                  progress: Progress | None = None, adaptive_tol: float | None = None,
                  plant_params: Params | None = None) -> Rollout:
    """Plain Python loop: numpy controller, pin.aba RK4 plant (fixed or adaptive steps).

    ``p``: the controller's nominal model; ``plant_params``: the plant's (default ``p``).
    With ``adaptive_tol`` each control period is integrated by step-doubling RK4 to that
    local error (max norm of the state difference), and one record is kept per period.
    """
    plant = PinocchioPlant(p if plant_params is None else plant_params, plant_cfg)
    ctrl_fn = _pin_controller(p, ctrl)
    model = plant.model
    n_m = plant_cfg.n_motor
    s = STATE.unpack(_state_vector(x0).copy())
    q, v, xi, v_prev = s["q"], s["v"], s["xi"], s["v_prev"]
    W_m = s["W_m"][:n_m]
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
            rows.append(np.concatenate([q, v, np.full(RECORD_SIZE - q.size - v.size, np.nan)]))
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
