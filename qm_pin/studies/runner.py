"""What a worker runs: one chunk of study rows -> one metrics record per row.

:func:`run_chunk` is the only function the scheduler ships to workers.  It never raises for
a bad run: a run that diverges, saturates, fails to solve or throws is a row with its
``status`` and ``status_detail``.  A worker is a long-lived process: whatever the
simulator or the optimiser caches (``load_robot``, compiled libraries under
``$QM_PIN_CACHE_DIR``) is built once per worker and reused by every chunk it runs.

Simulation kinds (``robustness``, ``gains``) go through :func:`simulate_rows`, the ONE
adapter to the simulator: today it calls the public ``qm_pin.sim.simulate`` per row on the
``pinocchio`` engine (the compiled CasADi loop bakes the plant parameters and the gains
into its code, so it would compile once per sample; a payload needs that engine anyway).
Until the simulator takes the plant's parameters as inputs, ``simulate`` has one
``Params`` for plant and controller: the sampled vehicle parameters (m, inertias, lengths,
b, Kd, Ir, I_body) reach the controller's model too, and only ``payload`` and ``motor_lag`` are
unknown to it.  The batch loop replaces this function, nothing else.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import replace

import numpy as np

from ..errors import QmPinError
from .definition import GAIN_CHANNELS, INERTIA_FACTOR, PARAM_FACTORS, StudyError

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

#: SimConfig fields a study's scenario may set (engine and params are the study's own).
SIM_SCENARIO_KEYS = ("controller", "duration", "t_start", "t_final", "dt", "control_every",
                     "start", "xy_feedback", "saturation", "motor_lag", "payload",
                     "rate_jumps", "hold_lead", "settle", "tilt_min")
REACH_SCENARIO_KEYS = ("problem", "knots", "horizon", "step", "solver", "max_iter")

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
            sim_config(scenario, {})
    except QmPinError as exc:
        raise StudyError(f"scenario: {exc}") from None


# ----------------------------------------------------------------------------- simulation
def sim_config(scenario: dict, values: dict):
    """The SimConfig of one row: the scenario with the row's factor values applied."""
    from ..params import TABLE_II, TABLE_III, PID
    from ..sim import SimConfig

    opts = dict(scenario)
    if opts.get("xy_feedback") is not None:
        opts["xy_feedback"] = tuple(opts["xy_feedback"])
    rel = {k: getattr(TABLE_II, k) * (1.0 + v) for k, v in values.items() if k in PARAM_FACTORS}
    if INERTIA_FACTOR in values:
        for k in ("Ix", "Iy", "Iz"):
            rel[k] = rel.get(k, getattr(TABLE_II, k)) * (1.0 + values[INERTIA_FACTOR])
    params = replace(TABLE_II, **rel) if rel else TABLE_II
    gains = TABLE_III
    for c in GAIN_CHANNELS:
        new = {k.split(".")[1]: v for k, v in values.items() if k.startswith(c + ".")}
        if new:
            old = getattr(gains, c)
            gains = replace(gains, **{c: PID(**{**old.__dict__, **new})})
    for k in ("payload", "motor_lag"):
        if k in values:
            opts[k] = values[k]
    return SimConfig(engine="pinocchio", params=params, gains=gains, **opts)


def _nan(x) -> float:
    return float("nan") if x is None else float(x)


def _sim_metrics(result) -> tuple[dict, str, str]:
    s, a = result.summary, result.arrays
    m = {f"track_{c}_{k}": _nan(s["tracking"][c][k]) for c in CHANNELS for k in ("max", "rms")}
    keep = a["t"] >= result.config.settle
    e = np.linalg.norm(a["ee_position"] - a["ee_desired"], axis=1)[keep]
    m["ee_error_max"] = float(np.max(e)) if e.size else math.nan
    m["ee_error_rms"] = float(np.sqrt(np.mean(e ** 2))) if e.size else math.nan
    m["max_rotor_speed"] = _nan(s["max_rotor_speed"])
    m["saturated_time_s"] = float(s["saturated_time_s"])
    m["sim_time_s"] = float(s["sim_time_s"])
    if s["status"] != "ok":
        return m, "diverged", s["status"]
    if s["saturated_time_s"] > 0:
        return m, "saturated", f"rotor command clipped for {s['saturated_time_s']:.4g} s"
    return m, "ok", "ok"


def simulate_rows(scenario: dict, rows: list[dict]) -> list[dict]:
    """THE adapter to the simulator (see the module docstring): metrics of each row."""
    from ..sim import simulate

    out = []
    for row in rows:
        tic, cpu = time.perf_counter(), time.process_time()
        try:
            m, status, detail = _sim_metrics(simulate(sim_config(scenario, row["values"])))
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
                          target=tuple(float(c) for c in target))


def _solve_reach(scenario: dict, target) -> tuple[dict, str, str]:
    """Solve as ``qm-pin optimize`` does (auto: gn, IPOPT after a control bound)."""
    from ocp import solve
    from ocp.run import EE_TOLERANCE, FEASIBILITY_TOLERANCE, choose_solver

    pb = reach_problem(scenario, target)
    asked = scenario.get("solver", "auto")
    max_iter = int(scenario.get("max_iter", 300))
    name = choose_solver(pb, asked)
    sol = solve(pb, name, max_iter=max_iter)
    if asked == "auto" and name == "gn" and sol.status == "control_bound_active":
        sol = solve(pb, "ipopt", warm=sol, max_iter=max_iter)
        name = "ipopt"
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
