"""Many closed-loop runs of one scenario, each on its own perturbed plant, in one call.

The controller keeps the nominal model of the base :class:`~qm_pin.sim.api.SimConfig`; each
*sample* changes only the plant (parameters unknown to the controller) and the initial
state.  One compiled loop serves every sample (the plant is a runtime input, see
:mod:`qm_pin.sim.closed_loop`); the runs go through threads (the compiled C releases the
GIL), and each returns a flat row of metrics, computed in compiled C in the thread that ran
the loop (:mod:`qm_pin.sim.metrics_c`; :func:`run_metrics` is the numpy reference it equals),
so studies can write it to a table.  Without a C compiler the loop runs on CasADi's virtual
machine (:class:`~qm_pin.sim.engines.VmLoop`) and the metrics in numpy
(:func:`~qm_pin.sim.metrics_c.numpy_metrics`): the same rows, slower::

    from qm_pin.sim import SimConfig
    from qm_pin.sim.batch import simulate_batch
    rows = simulate_batch(SimConfig(), [{"m": 0.5}, {"payload": 0.05, "motor_lag": 0.02}])

A sample is a mapping with any of:

* a :class:`qm_pin.model.params.Params` field (``m``, ``Ix``, ``L1``, ``b``, ``Kd``, ``g``,
  ``W_max``, ...): that parameter of the plant;
* ``payload`` (kg), ``motor_lag`` (s, or None), ``saturation`` (bool): plant options
  (default: the base configuration's);
* ``dq0`` (8: tangent offset of the initial configuration, applied with pin.integrate, m and
  rad) and ``dv0`` (8: offset of the initial velocity, m/s and rad/s);
* a controller gain ``<channel>_<Kp|Kd|Ki>`` (channel z, phi, theta, psi, th1, th2; Table III
  by default): the gains are runtime inputs too (a phi or theta gain also changes the
  reference's kick compensation, recomputed for that sample).

Row of metrics (:func:`run_metrics`): ``err_<c>_max`` and ``err_<c>_rms`` of the tracking
error of each channel ``c`` in x, y, z, psi, th1, th2 (m or rad, t >= settle), ``ee_err_max``
and ``ee_err_rms`` (m, end effector of the plant against the desired one), ``max_rotor_speed``
(rad/s), ``saturated_time_s``, ``status`` (``ok``, ``saturated``: some time with a demanded
W^2 < 0 or, with saturation, W_cmd > W_max; ``diverged``), ``reason``, ``sim_time_s``,
``wall_time_s``.
"""

from __future__ import annotations

import hashlib
import io
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, fields, replace
from functools import lru_cache
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pinocchio as pin

from ..infra import cache
from ..infra.errors import QmPinError
from ..model.params import PID, Gains, Params
from ..model.robot import load_robot
from .api import (SimConfig, control_reference, reference_configurations, time_grid,
                  initial_state)
from .closed_loop import gain_inputs
from .engines import CompiledLoop, Rollout, loop_for
from .layout import GAIN_CHANNELS, GAINS, RECORD, STATE
from .metrics_c import OUT, MetricsKernel
from .outputs import ee_positions
from .reference import ref_index, sample_reference

CHANNELS = ("x", "y", "z", "psi", "th1", "th2")
PLANT_OPTIONS = ("payload", "motor_lag", "saturation")
STATE_OFFSETS = ("dq0", "dv0")
METRICS = tuple(f"err_{c}_{k}" for c in CHANNELS for k in ("max", "rms")) + (
    "ee_err_max", "ee_err_rms", "max_rotor_speed", "saturated_time_s", "status", "reason",
    "sim_time_s", "wall_time_s")
_PARAM_NAMES = tuple(f.name for f in fields(Params))


def sample_keys() -> tuple[str, ...]:
    """Every key a sample may hold."""
    return _PARAM_NAMES + PLANT_OPTIONS + STATE_OFFSETS + tuple(n for n, _ in GAINS.parts)


def ee_positions_fast(p: Params, q: np.ndarray) -> np.ndarray:
    """(K, 3) end-effector positions in I of configurations q (K, 9), vectorised.

    The arm of docs/conventions.md: ``p_ee_B = (0, 0, -L0) + Rx(th1) [(-L1, 0, 0) +
    Ry(th2) (0, 0, -L2)]``, ``p_ee_I = p_B + R_IB p_ee_B`` (a test checks it against
    Pinocchio's frame placement).
    """
    return _ee_from_columns(p, np.ascontiguousarray(np.asarray(q, dtype=float).T)).T


def _ee_from_columns(p: Params, qT: np.ndarray) -> np.ndarray:
    """(3, K) end-effector positions of configurations given as rows (9, K)."""
    s1, c1, s2, c2 = np.sin(qT[7]), np.cos(qT[7]), np.sin(qT[8]), np.cos(qT[8])
    a_z = -p.L2 * c2
    b_x, b_y, b_z = -p.L1 - p.L2 * s2, -s1 * a_z, c1 * a_z - p.L0  # p_ee_B
    qx, qy, qz, qw = qT[3], qT[4], qT[5], qT[6]
    out = np.empty((3, qT.shape[1]))
    out[0] = qT[0] + ((1 - 2 * (qy * qy + qz * qz)) * b_x + 2 * (qx * qy - qz * qw) * b_y
                      + 2 * (qx * qz + qy * qw) * b_z)
    out[1] = qT[1] + (2 * (qx * qy + qz * qw) * b_x + (1 - 2 * (qx * qx + qz * qz)) * b_y
                      + 2 * (qy * qz - qx * qw) * b_z)
    out[2] = qT[2] + (2 * (qx * qz - qy * qw) * b_x + 2 * (qy * qz + qx * qw) * b_y
                      + (1 - 2 * (qx * qx + qy * qy)) * b_z)
    return out


def yaw_from_quaternions(q: np.ndarray) -> np.ndarray:
    """psi of ZYX Euler angles, atan2(R_IB[1, 0], R_IB[0, 0]), of configurations (K, 9)."""
    qx, qy, qz, qw = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
    return np.arctan2(2 * (qx * qy + qz * qw), 1 - 2 * (qy * qy + qz * qz))


# ----------------------------------------------------------------------------- scenario
#: Bump when the arrays of :func:`scenario_arrays` change meaning.
SCENARIO_FORMAT = "1"
_SCENARIO_ARRAYS = ("R", "x0", "desired", "ee_desired")


def compute_scenario_arrays(base: SimConfig) -> dict[str, np.ndarray]:
    """What every run of ``base`` shares: the controller's reference samples ``R`` at the
    control instants (N, N_REF), the initial state ``x0`` (STATE), the desired channels on
    the plant-step grid (K, 6) and the desired end effector (K, 3), m."""
    t_ctrl = time_grid(base)
    R = np.ascontiguousarray(control_reference(base, t_ctrl))
    r0 = sample_reference(base.params, base.reference(), t_ctrl[:1], base.controller)[0]
    t = np.arange(len(R) * base.control_every) * base.dt
    desired = base.reference().values(t)
    rows = np.minimum((t / (base.dt * base.control_every) + 1e-9).astype(int), len(R) - 1)
    att_d = R[rows][:, [ref_index("phi"), ref_index("theta")]]
    q_des = reference_configurations(desired, att_d)
    return {"R": R, "x0": initial_state(base, r0), "desired": desired,
            "ee_desired": ee_positions(load_robot(base.params), q_des)}


@lru_cache(maxsize=1)
def _source_digest() -> str:
    """SHA-256 of every source file of the qm_pin package (any code change: a new key)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def scenario_arrays(base: SimConfig) -> dict:
    """:func:`compute_scenario_arrays` of ``base``, loaded from the on-disk cache
    (``$QM_PIN_CACHE_DIR/scenarios``) when a checked copy is there, else computed (about
    1.4 s for the 7 s paper scenario) and stored, so that each study worker loads them in
    milliseconds.  The key covers every field of ``base`` and the source of the qm_pin
    package; the stamp, numpy's version too (see :mod:`qm_pin.infra.cache`).  Any cache problem
    means: computed here, not stored.  ``"loaded"``: whether they came from the cache."""
    content = repr((SCENARIO_FORMAT, asdict(base), _source_digest())).encode()
    name = f"batch-{hashlib.sha256(content).hexdigest()[:24]}.npz"
    versions = cache.version_stamp(numpy=np.__version__, source=_source_digest())
    arrays, _ = _load_scenario(cache.existing("scenarios", name), versions)
    if arrays is not None:
        return {**arrays, "loaded": True}
    try:
        path = cache.subfolder("scenarios") / name
        with cache.build_lock(path):
            arrays, why = _load_scenario(path, versions)  # another worker may have stored them
            if arrays is not None:
                return {**arrays, "loaded": True}
            if why != "missing":
                cache.note(f"cached scenario arrays {path.name} are unusable ({why}); "
                           "recomputing them")
            arrays = compute_scenario_arrays(base)
            buffer = io.BytesIO()
            np.savez(buffer, **arrays)
            cache.discard(path)
            cache.atomic_write_bytes(path, buffer.getvalue())
            cache.write_stamp(path, versions)
            return {**arrays, "loaded": False}
    except (OSError, QmPinError):  # an unusable cache: computed, not stored
        return {**compute_scenario_arrays(base), "loaded": False}


def _load_scenario(path: Path, versions: dict) -> tuple[dict | None, str | None]:
    """(arrays, None) of a checked cache entry, else (None, why not)."""
    why = cache.check(path, versions)
    if why is not None:
        return None, why
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: np.ascontiguousarray(data[k]) for k in _SCENARIO_ARRAYS}, None
    except (OSError, ValueError, KeyError) as exc:
        return None, f"unreadable: {type(exc).__name__}"


class BatchSimulator:
    """The base scenario set up once (reference, initial state, desired end effector:
    :func:`scenario_arrays`, from the on-disk cache when there; the compiled loop);
    :meth:`run` simulates samples on it.  Build one per process and reuse it
    (:func:`batch_simulator` memoises them)."""

    def __init__(self, base: SimConfig) -> None:
        if base.engine != "casadi" or base.integrator != "rk4":
            raise QmPinError("batch runs use engine 'casadi' with integrator 'rk4', got "
                             f"engine '{base.engine}', integrator '{base.integrator}'")
        self.base = base
        arrays = scenario_arrays(base)
        self.loaded = arrays.pop("loaded")  #: the arrays came from the on-disk cache
        self.R, self.x0 = arrays["R"], arrays["x0"]
        self.desired, self.ee_desired = arrays["desired"], arrays["ee_desired"]
        self.t = np.arange(len(self.desired)) * base.dt
        self.spec = base.loop_spec(len(self.R))
        self._refs: dict = {}
        self._k_base = gain_inputs(base.gains)
        loop = loop_for(self.spec)   # a VmLoop without a C compiler (same rows, slower)
        # compiled loops (one workspace and record buffer each) kept between calls: a run
        # takes one from this free list and gives it back (threads never share one)
        self._free_loops: list[CompiledLoop] = [loop]
        self._first_loop = loop
        self._loops_lock = threading.Lock()
        self._kernel = MetricsKernel(self.desired, self.ee_desired)

    # ------------------------------------------------------------------ samples
    def plant_of(self, sample: Mapping) -> tuple[SimConfig, np.ndarray]:
        """(configuration with the sample's plant, initial state) of one sample."""
        unknown = sorted(set(sample) - set(sample_keys()))
        if unknown:
            raise QmPinError(f"unknown sample key(s) {', '.join(unknown)} (allowed: "
                             f"{', '.join(sample_keys())})")
        base = self.base
        changes = {k: sample[k] for k in _PARAM_NAMES if k in sample}
        plant = base.plant.replace(**changes) if changes else base.plant
        options = {k: sample[k] for k in PLANT_OPTIONS if k in sample}
        gain_keys = [n for n, _ in GAINS.parts if n in sample]
        if gain_keys:
            options["gains"] = _gains(base.gains, sample)
        cfg = replace(base, plant_params=plant, **options)
        x0 = self.x0.copy()
        if "dq0" in sample or "dv0" in sample:
            s = STATE.unpack(x0)
            dq = _offset(sample, "dq0")
            dv = _offset(sample, "dv0")
            q = pin.integrate(load_robot(base.params).model, s["q"], dq)
            v = s["v"] + dv
            x0 = STATE.pack(q=q, v=v, xi=s["xi"], W_m=s["W_m"], v_prev=v)
        return cfg, x0

    def run(self, samples: Sequence[Mapping], threads: int = 0) -> list[dict]:
        """One row of metrics per sample (same order); ``threads`` at once (0: one per
        core).  A diverging run is a row with ``status = 'diverged'``.

        Every sample is checked before any run.  Each thread runs the compiled loop and
        then the compiled metrics (:mod:`qm_pin.sim.metrics_c`) on its own kept
        :class:`~qm_pin.sim.engines.CompiledLoop`, both with the GIL released."""
        plants = [self.plant_of(s) for s in samples]
        jobs = [(cfg, cfg.plant_inputs(), x0, self._k_base if cfg.gains is self.base.gains
                 else gain_inputs(cfg.gains), self.reference_of(cfg)) for cfg, x0 in plants]
        n_threads = threads if threads > 0 else (os.cpu_count() or 1)
        n_threads = max(1, min(n_threads, len(jobs)))
        loops = self._take_loops(n_threads)
        try:
            if n_threads == 1:
                return [self._run_one(loops[0], job) for job in jobs]
            out: list = [None] * len(jobs)
            todo = iter(range(len(jobs)))
            lock = threading.Lock()

            def work(loop: CompiledLoop) -> None:
                while True:
                    with lock:
                        i = next(todo, None)
                    if i is None:
                        return
                    out[i] = self._run_one(loop, jobs[i])

            with ThreadPoolExecutor(n_threads) as pool:
                for f in [pool.submit(work, loop) for loop in loops]:
                    f.result()
            return out
        finally:
            with self._loops_lock:
                self._free_loops.extend(loops)

    def _take_loops(self, n: int) -> list[CompiledLoop]:
        with self._loops_lock:
            loops = [self._free_loops.pop() for _ in range(min(n, len(self._free_loops)))]
        while len(loops) < n:
            loops.append(self._first_loop.sibling())
        return loops

    def _run_one(self, loop: CompiledLoop, job) -> dict:
        cfg, theta, x0, gains, R = job
        rollout = loop.run(theta, x0, R, self.base.tilt_min, reuse=True, gains=gains)
        return self.metrics(cfg, rollout)

    def reference_of(self, cfg: SimConfig) -> np.ndarray:
        """The controller's reference samples for ``cfg`` (the base's unless the phi/theta
        gains, which set the kick compensation of the rate jumps, differ)."""
        key = (cfg.gains.phi, cfg.gains.theta)
        if not cfg.rate_jumps or key == (self.base.gains.phi, self.base.gains.theta):
            return self.R
        if key not in self._refs:
            self._refs[key] = np.ascontiguousarray(control_reference(cfg, time_grid(cfg)))
        return self._refs[key]

    def metrics(self, cfg: SimConfig, rollout: Rollout) -> dict:
        """The row of metrics of ``rollout`` (compiled: equal to :func:`run_metrics`)."""
        K = len(rollout.t)
        k0 = int(np.searchsorted(rollout.t, cfg.settle, side="left"))
        p = cfg.plant
        out = OUT.unpack(self._kernel(rollout.records, k0, p.L0, p.L1, p.L2, p.W_max,
                                      cfg.saturation))
        row: dict = {}
        for j, c in enumerate(CHANNELS):
            row[f"err_{c}_max"] = float(out["err_max"][j])
            row[f"err_{c}_rms"] = float(out["err_rms"][j])
        row["ee_err_max"] = float(out["ee_err_max"][0])
        row["ee_err_rms"] = float(out["ee_err_rms"][0])
        row["max_rotor_speed"] = float(out["max_rotor_speed"][0])
        row["saturated_time_s"] = float(int(out["saturated_steps"][0]) * cfg.dt)
        return _finish_row(row, rollout, K * cfg.dt)


def _gains(base: Gains, sample: Mapping) -> Gains:
    """``base`` with the gains named in the sample changed (finite numbers)."""
    out = {}
    for c in GAIN_CHANNELS:
        pid = getattr(base, c)
        values = []
        for k in ("Kp", "Kd", "Ki"):
            value = sample.get(f"{c}_{k}", getattr(pid, k))
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise QmPinError(f"sample key {c}_{k} must be a finite number, got {value!r}")
            values.append(float(value))
        out[c] = PID(*values)
    return Gains(**out)


def _offset(sample: Mapping, key: str) -> np.ndarray:
    if key not in sample:
        return np.zeros(8)
    value = np.asarray(sample[key], dtype=float)
    if value.shape != (8,) or not np.all(np.isfinite(value)):
        raise QmPinError(f"sample key {key} must be 8 finite numbers, got {sample[key]!r}")
    return value


def run_metrics(cfg: SimConfig, rollout: Rollout, desired: np.ndarray,
                ee_desired: np.ndarray) -> dict:
    """The row of metrics (see the module docstring) of one rollout; ``desired`` (K, 6) and
    ``ee_desired`` (K, 3) on the plant-step grid of the full run."""
    K = len(rollout.t)
    step = cfg.dt
    k0 = int(np.searchsorted(rollout.t, cfg.settle, side="left"))  # t sorted: t >= settle
    recT = np.ascontiguousarray(rollout.records.T)  # one row per field: contiguous below
    rec = {name: recT[sl] for name, sl in RECORD.slices.items()}
    qT = rec["q"][:, k0:]
    row: dict = {}
    des = desired[k0:K]
    psi = np.arctan2(2 * (qT[3] * qT[4] + qT[5] * qT[6]), 1 - 2 * (qT[4] ** 2 + qT[5] ** 2))
    for j, (c, actual) in enumerate(zip(CHANNELS, (qT[0], qT[1], qT[2], psi, qT[7], qT[8]))):
        e = actual - des[:, j]
        row[f"err_{c}_max"] = float(np.max(np.abs(e))) if e.size else math.nan
        row[f"err_{c}_rms"] = float(np.sqrt(np.dot(e, e) / e.size)) if e.size else math.nan
    d_ee = _ee_from_columns(cfg.plant, qT) - ee_desired[k0:K].T
    ee = np.sqrt(d_ee[0] ** 2 + d_ee[1] ** 2 + d_ee[2] ** 2)
    row["ee_err_max"] = float(np.max(ee)) if ee.size else math.nan
    row["ee_err_rms"] = float(np.sqrt(np.dot(ee, ee) / ee.size)) if ee.size else math.nan
    row["max_rotor_speed"] = float(np.max(rec["rotor_speed"])) if K else math.nan
    saturated = rec["W2_min"][0] < 0.0
    if cfg.saturation:
        saturated = saturated | (rec["W_cmd_max"][0] > cfg.plant.W_max)
    row["saturated_time_s"] = float(np.sum(saturated) * step)
    return _finish_row(row, rollout, K * step)


def _finish_row(row: dict, rollout: Rollout, sim_time_s: float) -> dict:
    """``row`` with status, reason, simulated and wall time."""
    if rollout.bad is not None:
        row["status"], row["reason"] = "diverged", rollout.bad
    else:
        row["status"] = "saturated" if row["saturated_time_s"] > 0 else "ok"
        row["reason"] = ""
    row["sim_time_s"] = sim_time_s
    row["wall_time_s"] = rollout.wall_time_s
    return row


@lru_cache(maxsize=4)
def batch_simulator(base: SimConfig) -> BatchSimulator:
    """The memoised :class:`BatchSimulator` of ``base`` (built once per process)."""
    return BatchSimulator(base)


def simulate_batch(base: SimConfig, samples: Sequence[Mapping], threads: int = 0) -> list[dict]:
    """One row of metrics per sample: the base scenario on each sample's plant."""
    return batch_simulator(base).run(samples, threads)
