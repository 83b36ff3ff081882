"""What a worker runs: one chunk of study rows -> one metrics record per row.

:func:`run_chunk` is the only function the scheduler ships to workers.  It never raises for
a bad run: a run that diverges, saturates, fails to solve or throws is a row with its
``status`` and ``status_detail``.  A worker is a long-lived process: whatever the
simulator or the optimiser caches (``load_robot``, compiled libraries under
``$QM_PIN_CACHE_DIR``) is built once per worker and reused by every chunk it runs.

Simulation kinds (``robustness``, ``gains``) go through :func:`simulate_rows`, the ONE
adapter to the simulator: every row runs on the worker's
:class:`qm_pin.sim.batch.BatchSimulator` of the scenario (built or loaded from
``$QM_PIN_CACHE_DIR`` once per process by :func:`qm_pin.sim.batch.batch_simulator`: one
compiled closed loop for every sample, no per-row compile).  The controller keeps the
scenario's nominal model (its ``params``, Table II by default; Table III unless a gains
study sets the gains); the
sampled parameters, payload and motor lag are the PLANT's only (unknown to the controller),
and the initial-state errors offset the plant's initial state (:func:`plant_sample`).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import replace

import numpy as np

from ..infra.errors import QmPinError
from .definition import GAIN_CHANNELS, INERTIA_FACTOR, PARAM_FACTORS, STATE_FACTORS, StudyError

CHANNELS = ("x", "y", "z", "psi", "th1", "th2")
#: Metric columns of the simulation kinds (float unless noted), in table order.
SIM_METRICS = tuple(f"track_{c}_{s}" for c in CHANNELS for s in ("max", "rms")) + (
    "ee_error_max", "ee_error_rms", "max_rotor_speed", "saturated_time_s", "sim_time_s")
REACH_METRICS = ("success", "cost", "ee_final_error_m", "max_constraint_violation",
                 "active_bounds", "iterations", "solve_time_s", "solver")
#: Statuses of a row: ok; diverged (simulation stopped on a bad state); saturated (rotor
#: command clipped some time); failed (target not reached, or refused as unreachable);
#: error (the run raised: e.g. a sampled parameter set that is not physical).
STATUSES = ("ok", "diverged", "saturated", "failed", "error")

#: SimConfig fields a study's scenario may set (the engine is the study's own); ``params``:
#: the nominal model as a mapping of Params fields (``qm-pin study --params TOML``).
SIM_SCENARIO_KEYS = ("controller", "duration", "t_start", "t_final", "dt", "control_every",
                     "start", "xy_feedback", "saturation", "motor_lag", "payload",
                     "rate_jumps", "hold_lead", "settle", "tilt_min", "params")
REACH_SCENARIO_KEYS = ("problem", "knots", "horizon", "step", "solver", "max_iter", "params")

def worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except (ImportError, ValueError):
        return f"local-{os.getpid()}"


def check_scenario(kind: str, scenario: dict) -> None:
    """StudyError naming an unknown scenario key or a bad value (before any run)."""
    allowed = REACH_SCENARIO_KEYS if kind == "reach-map" else SIM_SCENARIO_KEYS
    unknown = sorted(set(scenario) - set(allowed))
    if unknown:
        raise StudyError(f"unknown scenario option(s) {', '.join(unknown)} for a {kind} "
                         f"study (known: {', '.join(allowed)})")
    try:
        if kind == "reach-map":
            reach_problem(scenario, (0.0, 0.0, 0.0))
        else:
            base_config(scenario)
    except QmPinError as exc:
        raise StudyError(f"scenario: {exc}") from None


# ----------------------------------------------------------------------------- simulation
def base_config(scenario: dict):
    """The scenario's nominal SimConfig (compiled ``casadi`` engine, the scenario's params
    (Table II by default) and Table III): the controller's model of every row, and the plant
    of a row that samples nothing."""
    from ..sim import SimConfig

    opts = dict(scenario)
    if opts.get("xy_feedback") is not None:
        opts["xy_feedback"] = tuple(opts["xy_feedback"])
    if "params" in opts:
        opts["params"] = nominal_params(scenario)
    return SimConfig(engine="casadi", integrator="rk4", **opts)


def nominal_params(scenario: dict):
    """The scenario's nominal Params: its ``params`` mapping over Table II."""
    from ..model.params import TABLE_II, Params

    if "params" not in scenario:
        return TABLE_II
    return Params.from_dict(scenario["params"], source="scenario params")


def plant_values(values: dict, nominal=None) -> dict:
    """The row's plant parameters (Params fields: the ``nominal`` value, Table II by default,
    x (1 + e)), plant options (payload, motor_lag) and gains (``<channel>_<K>``) as a batch
    sample's keys; the initial-state factors are left to :func:`plant_sample`."""
    from ..model.params import TABLE_II

    p = TABLE_II if nominal is None else nominal
    out = {k: getattr(p, k) * (1.0 + v) for k, v in values.items() if k in PARAM_FACTORS}
    if INERTIA_FACTOR in values:
        for k in ("Ix", "Iy", "Iz"):
            out[k] = out.get(k, getattr(p, k)) * (1.0 + values[INERTIA_FACTOR])
    for k in ("payload", "motor_lag"):
        if k in values:
            out[k] = values[k]
    for k, v in values.items():
        if k.split(".")[0] in GAIN_CHANNELS:
            out[k.replace(".", "_")] = v
    return out


def _vector(values: dict, name: str) -> np.ndarray:
    return np.array([values.get(f"{name}.{c}", 0.0) for c in STATE_FACTORS[name]])


def initial_offsets(values: dict, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(dq0, dv0) of the batch loop (tangent offsets, pin.integrate) that move the initial
    state ``q0`` by the row's initial-state errors, or None if it has none:
    ``x0_position`` (m, frame I) exactly, ``x0_attitude`` (rotation vector in B: R_IB0 exp(w)),
    ``x0_arm`` (th1, th2), ``x0_velocity`` (m/s, frame I, added to v_B as R_IB^T dv_I with
    the perturbed attitude)."""
    import pinocchio as pin

    if not any(c.split(".")[0] in STATE_FACTORS for c in values):
        return None
    dp_I, dv_I = _vector(values, "x0_position"), _vector(values, "x0_velocity")
    w_B, d_arm = _vector(values, "x0_attitude"), _vector(values, "x0_arm")
    R_IB0 = pin.Quaternion(np.asarray(q0[3:7], dtype=float)).matrix()
    # free-flyer pin.integrate: p = p0 + R_IB0 V(w) v, R = R_IB0 exp(w); V(w) from exp6
    V = np.column_stack([pin.exp6(pin.Motion(e, w_B)).translation for e in np.eye(3)])
    dq = np.concatenate([np.linalg.solve(V, R_IB0.T @ dp_I), w_B, d_arm])
    R_IB = R_IB0 @ pin.exp3(w_B)
    dv = np.concatenate([R_IB.T @ dv_I, np.zeros(5)])
    return dq, dv


def plant_sample(values: dict, q0: np.ndarray, nominal=None) -> dict:
    """The :mod:`qm_pin.sim.batch` sample of a row (plant, gains, initial-state offsets);
    ``nominal``: the scenario's Params (Table II by default)."""
    sample = plant_values(values, nominal)
    offsets = initial_offsets(values, q0)
    if offsets is not None:
        sample["dq0"], sample["dv0"] = offsets
    return sample


def sim_config(scenario: dict, values: dict):
    """The SimConfig with which one ``qm_pin.sim.simulate`` call reproduces the row (plant
    parameters as ``plant_params``, the controller on the nominal model); rows with an
    initial-state error have none (simulate() starts on the reference)."""
    if any(c.split(".")[0] in STATE_FACTORS for c in values):
        raise StudyError("a row with an initial-state error has no simulate() equivalent")
    base = base_config(scenario)
    sample = plant_values(values, base.params)
    changes = {k: sample[k] for k in sample if k in base.params.__dataclass_fields__}
    opts = {k: sample[k] for k in ("payload", "motor_lag") if k in sample}
    plant = base.params.replace(**changes) if changes else None
    cfg = replace(base, plant_params=plant, **opts)
    gain_keys = {k: v for k, v in sample.items() if k.split("_")[0] in GAIN_CHANNELS
                 and k not in changes}
    if gain_keys:
        from ..model.params import PID, Gains

        g = {c: getattr(cfg.gains, c) for c in GAIN_CHANNELS}
        for k, v in gain_keys.items():
            c, K = k.split("_")
            g[c] = PID(**{**g[c].__dict__, K: v})
        cfg = replace(cfg, gains=Gains(**g))
    return cfg


#: Batch metric names -> the study table's.
_BATCH_NAMES = {**{f"err_{c}_{k}": f"track_{c}_{k}" for c in CHANNELS for k in ("max", "rms")},
                "ee_err_max": "ee_error_max", "ee_err_rms": "ee_error_rms",
                "max_rotor_speed": "max_rotor_speed", "saturated_time_s": "saturated_time_s",
                "sim_time_s": "sim_time_s"}


def _batch_metrics(r: dict) -> tuple[dict, str, str]:
    m = {new: float(r[old]) for old, new in _BATCH_NAMES.items()}
    if r["status"] == "diverged":
        return m, "diverged", r["reason"]
    if r["status"] == "saturated":
        return m, "saturated", (f"rotor command clipped (or W^2 < 0 demanded) for "
                                f"{r['saturated_time_s']:.4g} s")
    return m, "ok", "ok"


def simulate_rows(scenario: dict, rows: list[dict]) -> list[dict]:
    """THE adapter to the simulator (see the module docstring): metrics of each row, each
    run alone on the process's BatchSimulator (one thread: a Dask worker is one core)."""
    from ..sim.batch import batch_simulator
    from ..sim.layout import STATE

    try:
        base = base_config(scenario)
        sim = batch_simulator(base)  # once per process (memoised)
        q0 = STATE.part(sim.x0, "q")
    except Exception as exc:  # noqa: BLE001 - no simulator: every row says why
        sim, why = None, _one_line(exc)
    out = []
    for row in rows:
        tic, cpu = time.perf_counter(), time.process_time()
        try:
            if sim is None:
                raise QmPinError(why)
            (r,) = sim.run([plant_sample(row["values"], q0, base.params)], threads=1)
            m, status, detail = _batch_metrics(r)
        except Exception as exc:  # noqa: BLE001 - a failed run is a row, never a crash
            m, status, detail = {k: math.nan for k in SIM_METRICS}, "error", _one_line(exc)
        out.append({**m, "status": status, "status_detail": detail,
                    "wall_time_s": time.perf_counter() - tic,
                    "cpu_time_s": time.process_time() - cpu})
    return out


# ----------------------------------------------------------------------------- reach map
def reach_problem(scenario: dict, target):
    """The ``qm-pin optimize`` problem (canonical or demining, its bounds) for ``target``."""
    from ocp import PROBLEMS, OcpError

    name = scenario.get("problem", "canonical")
    if name not in PROBLEMS:
        raise OcpError(f"unknown problem '{name}' (choose {', '.join(PROBLEMS)})")
    knots = int(scenario.get("knots", 50))
    horizon = float(scenario.get("horizon", 2.0))
    if knots < 2:
        raise OcpError(f"knots must be >= 2, got {knots}")
    if not (math.isfinite(horizon) and horizon > 0):
        raise OcpError(f"horizon must be > 0 s, got {horizon}")
    return PROBLEMS[name](knots=knots, horizon=horizon, step=scenario.get("step", "euler"),
                          target=tuple(float(c) for c in target),
                          params=nominal_params(scenario))


def _solve_reach(scenario: dict, target) -> tuple[dict, str, str]:
    """Solve as ``qm-pin optimize`` does (:func:`ocp.solve`: auto by default, gn handing
    over to csolver when it ends on a control bound or without its certificate)."""
    from ocp import solve
    from ocp.run import EE_TOLERANCE, FEASIBILITY_TOLERANCE
    from ocp.solvers import DEFAULT_MAX_ITER

    pb = reach_problem(scenario, target)
    sol = solve(pb, scenario.get("solver", "auto"),
                max_iter=int(scenario.get("max_iter", DEFAULT_MAX_ITER)))
    name = sol.solver
    s = sol.summary()
    ok = (s["success"] and max(s["ee_target_errors_m"]) <= EE_TOLERANCE
          and s["max_constraint_violation"] <= FEASIBILITY_TOLERANCE)
    m = {"success": bool(ok), "cost": float(s["cost"]),
         "ee_final_error_m": float(s["ee_final_error_m"]),
         "max_constraint_violation": float(s["max_constraint_violation"]),
         "active_bounds": ",".join(s["active_bounds"]), "iterations": int(s["iterations"]),
         "solve_time_s": float(s["solve_time_s"]), "solver": name}
    return m, "ok" if ok else "failed", str(s["status"])


def reach_rows(scenario: dict, rows: list[dict]) -> list[dict]:
    out = []
    for row in rows:
        v = row["values"]
        tic, cpu = time.perf_counter(), time.process_time()
        try:
            m, status, detail = _solve_reach(scenario, (v["x"], v["y"], v["z"]))
        except Exception as exc:  # noqa: BLE001 - a failed solve is a row
            status = "failed" if isinstance(exc, QmPinError) else "error"
            m = {"success": False, "cost": math.nan, "ee_final_error_m": math.nan,
                 "max_constraint_violation": math.nan, "active_bounds": "",
                 "iterations": -1, "solve_time_s": math.nan, "solver": ""}
            detail = _one_line(exc)
        out.append({**m, "status": status, "status_detail": detail,
                    "wall_time_s": time.perf_counter() - tic,
                    "cpu_time_s": time.process_time() - cpu})
    return out


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200] if text else ''}"


# ----------------------------------------------------------------------------- chunk
def run_chunk(kind: str, scenario: dict, rows: list[dict]) -> list[dict]:
    """One record per row: {"row", "seed", <factor values>, <metrics>, "status",
    "status_detail", "wall_time_s", "cpu_time_s" (of the worker process), "worker"}, in
    the order of ``rows``."""
    runner = reach_rows if kind == "reach-map" else simulate_rows
    worker = worker_name()
    metrics = runner(scenario, rows)
    return [{"row": r["row"], "seed": r["seed"], **r["values"], **m, "worker": worker}
            for r, m in zip(rows, metrics)]
