"""Side by side: the paper's feedback-linearization controller (``--track fl``, :mod:`ocp.tracking`)
and the MPC on the same optimal reference and the same plant errors.

The FL run is ``qm_pin.sim.simulate`` of the optimum's C4 spline references
(:class:`ocp.tracking.OptimalReference`) over the optimum's horizon, the plant with the
same :class:`ocp.mpc.plant.PlantError` (masses, inertias, b, payload, motor lag,
saturation; no measurement noise: the FL simulator has none).  Both end-effector errors are
measured the same way: against the optimal end-effector path (linear between the knots) at
every plant step of [0, T].
"""

from __future__ import annotations

import numpy as np

from ..results import Solution
from ..tracking import OptimalReference
from .plant import PlantError
from .reference import TrajectoryReference


def run_fl(sol: Solution, plant_error: PlantError | None = None,
           xy_feedback: tuple[float, float] | None = None) -> dict:
    """{"status", "t", "err" (m), "ee_error_m": {max, rms, final}} of the FL controller."""
    from qm_pin.sim import SimConfig, simulate

    plant_error = PlantError() if plant_error is None else plant_error
    reference = OptimalReference(sol)

    class _Config(SimConfig):
        def reference(self):  # the optimal motion instead of the paper's quintics
            return reference

    p = sol.problem.vehicle.params
    cfg = _Config(duration=sol.horizon, t_final=sol.horizon, dt=1e-3, settle=0.0,
                  xy_feedback=xy_feedback, params=p, plant_params=plant_error.params(p),
                  payload=plant_error.payload, motor_lag=plant_error.motor_lag,
                  saturation=plant_error.saturation)
    result = simulate(cfg)
    a = result.arrays
    ref = TrajectoryReference.from_solution(sol)
    _, _, ee_ref = ref.sample(a["t"])
    err = np.linalg.norm(a["ee_position"] - ee_ref, axis=1)
    stats = {"max": float(np.nanmax(err)), "rms": float(np.sqrt(np.nanmean(err ** 2))),
             "final": float(err[-1])} if err.size else {"max": None, "rms": None,
                                                         "final": None}
    return {"status": result.summary["status"], "t": a["t"], "err": err,
            "ee_error_m": stats}


def comparison_rows(mpc_summary: dict, fl: dict) -> list[dict]:
    """Rows of the comparison table (errors in mm over [0, T])."""
    def row(name, status, s):
        return {"controller": name, "status": status,
                "ee_max_mm": None if s["max"] is None else s["max"] * 1e3,
                "ee_rms_mm": None if s["rms"] is None else s["rms"] * 1e3,
                "ee_at_T_mm": None if s["final"] is None else s["final"] * 1e3}

    return [row("FL (paper)", fl["status"], fl["ee_error_m"]),
            row("MPC", mpc_summary["status"], mpc_summary["ee_error_m"])]


def comparison_table(rows: list[dict]) -> str:
    from qm_pin.infra.report import table

    return table(("controller", "status", "ee max (mm)", "ee rms (mm)", "ee at T (mm)"),
                 [(r["controller"], r["status"], r["ee_max_mm"], r["ee_rms_mm"],
                   r["ee_at_T_mm"]) for r in rows])
