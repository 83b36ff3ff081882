"""Closed-loop tracking of an optimal motion by the paper's controller (``--track``).

The optimal X, Y, Z (body position in I), psi (ZYX yaw) and th1, th2 at the knots become
C4-smooth references (:mod:`ocp.smooth`: the controller feeds forward up to the 4th
derivative through phi_d, theta_d of eqs. 56-57), and the simulator of :mod:`qm_pin.sim`
runs the paper's controller on the Pinocchio plant (rotor speeds, gyroscopic term, RK4).
The report compares the simulated end effector with the optimal one at every knot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .lie import BASE_NQ, BASE_NV
from .plots import euler_zyx_deg
from .results import Solution
from .smooth import MAX_ORDER, SplineChannel

CHANNELS = ("x", "y", "z", "psi", "th1", "th2")


class OptimalReference:
    """The six reference channels through an optimal motion (the sim's Reference interface)."""

    def __init__(self, sol: Solution, smoothing: float = 4.0) -> None:
        """``smoothing``: spline grid spacing in units of the OCP's dt."""
        t, q, v = sol.t, sol.q, sol.v
        h = float(t[1] - t[0])
        psi = np.unwrap(np.radians(euler_zyx_deg(q)[:, 2]))
        veh = sol.problem.vehicle       # the paper's: two joints (track() checks it)
        joints_v = slice(BASE_NV, veh.nv)
        samples = np.column_stack([q[:, 0:3], psi, q[:, veh.joint_q]])
        rates = np.column_stack([_inertial_velocity(q, v), _yaw_rate(samples[:, 3], h),
                                 v[:, joints_v]])
        intervals = max(2, int(round((t[-1] - t[0]) / (smoothing * h))))
        self._channels = [SplineChannel(t, samples[:, j], rates[:, j], intervals)
                          for j in range(len(CHANNELS))]
        self.t_end_value = float(t[-1])

    @property
    def t_end(self) -> float:
        return self.t_end_value

    def channels(self) -> tuple:
        return tuple(self._channels)

    def values(self, t, order: int = 0) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.stack([c.derivative(t, order) for c in self._channels], axis=1)

    def jump_times(self) -> list[float]:
        """No derivative up to the 4th jumps inside the span (C4 spline)."""
        return []

    def jets(self, t, side: str = "right") -> np.ndarray:
        """Derivatives 0..5 of every channel: ``(len(t), 6, 6)`` (``side``: unused, C4)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.empty((t.size, len(CHANNELS), MAX_ORDER + 1))
        for j, c in enumerate(self._channels):
            for k in range(MAX_ORDER + 1):
                out[:, j, k] = c.derivative(t, k)
        return out


def _inertial_velocity(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """p_dot_I = R_IB v_B at every knot (m/s)."""
    from qm_pin.model.lie import quat_to_R

    return np.array([np.asarray(quat_to_R(qq[3:BASE_NQ]), dtype=float) @ vv[:3]
                     for qq, vv in zip(q, v, strict=True)])


def _yaw_rate(psi: np.ndarray, h: float) -> np.ndarray:
    return np.gradient(psi, h)


@dataclass
class TrackingReport:
    """End-effector tracking error of the closed loop against the optimal motion (m)."""

    status: str
    ee_error_max: float
    ee_error_rms: float
    ee_error_final: float
    paths: dict[str, Path] = field(default_factory=dict)
    reason: str = ""   #: why the status is not ok (qm_pin.infra.status), "" for ok

    def text(self) -> str:
        return (f"closed-loop tracking ({self.status}): end-effector error against the "
                f"optimal path max {self.ee_error_max:.4f} m, rms {self.ee_error_rms:.4f} m, "
                f"final {self.ee_error_final:.4f} m")

    def as_dict(self) -> dict:
        return {"status": self.status, "ee_error_max_m": self.ee_error_max,
                "ee_error_rms_m": self.ee_error_rms, "ee_error_final_m": self.ee_error_final}


def track(sol: Solution, out_dir: str | Path | None = None, dt: float = 1e-3,
          xy_feedback: tuple[float, float] | None = None) -> TrackingReport:
    """Simulate the paper's controller tracking ``sol``; save the run in out_dir/track (one
    set: the simulation's files and tracking.json)."""
    from qm_pin.infra.atomic import OutputSet, save_json
    from qm_pin.sim import SimConfig, save_results, simulate

    if sol.problem.vehicle.params is None:
        from .problem import OcpError

        raise OcpError(f"--track needs the paper's vehicle (its controller and plant); "
                       f"'{sol.problem.vehicle.name}' has none")
    reference = OptimalReference(sol)

    class _Config(SimConfig):
        def reference(self):  # the optimal motion instead of the paper's quintics
            return reference

    cfg = _Config(duration=sol.horizon, t_final=sol.horizon, dt=dt, settle=0.0,
                  xy_feedback=xy_feedback, params=sol.problem.vehicle.params)
    result = simulate(cfg)
    report = _compare(sol, result.arrays, result.summary["status"])
    report.reason = result.summary["status_reason"]
    if out_dir is not None:
        folder = Path(out_dir) / "track"
        with OutputSet(folder) as outs:
            report.paths = save_results(result, folder, html=False)
            save_json(outs.stage("tracking.json"), report.as_dict())
        report.paths["tracking"] = outs.final("tracking.json")
    return report


def _compare(sol: Solution, arrays: dict, status: str) -> TrackingReport:
    t_sim, ee_sim = arrays["t"], arrays["ee_position"]
    ee_opt = sol.ee_position()
    rows = np.searchsorted(t_sim, sol.t - 1e-9)
    ok = rows < len(t_sim)
    err = np.linalg.norm(ee_sim[rows[ok]] - ee_opt[ok], axis=1)
    if err.size == 0:
        return TrackingReport(status, float("nan"), float("nan"), float("nan"))
    return TrackingReport(status, float(err.max()), float(np.sqrt(np.mean(err ** 2))),
                          float(err[-1]))
