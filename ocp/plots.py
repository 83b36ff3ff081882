"""Figure of a solution: states, controls and the end-effector path."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from qm_pin.atomic import savefig

if TYPE_CHECKING:  # pragma: no cover
    from .results import Solution


def _euler_deg(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (phi, theta, psi), degrees, of the base quaternions (x, y, z, w)."""
    x, y, z, w = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
    phi = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    psi = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(np.c_[phi, theta, psi])


def plot_solution(sol: "Solution", path: str | Path) -> Path:
    """Save a 2x3 figure: body position, attitude, joints, thrusts, torques, EE path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, q, U = sol.t, sol.q, sol.U
    p_ee = sol.ee_position()
    fig = plt.figure(figsize=(13, 7))
    ax = fig.add_subplot(2, 3, 1)
    ax.plot(t, q[:, 0:3])
    ax.set(title="body position p_I (m)", xlabel="t (s)")
    ax.legend(["x", "y", "z"])
    ax = fig.add_subplot(2, 3, 2)
    ax.plot(t, _euler_deg(q))
    ax.set(title="attitude ZYX (deg)", xlabel="t (s)")
    ax.legend(["roll", "pitch", "yaw"])
    ax = fig.add_subplot(2, 3, 3)
    ax.plot(t, np.degrees(q[:, 7:9]))
    ax.set(title="joint angles (deg)", xlabel="t (s)")
    ax.legend(["th1", "th2"])
    ax = fig.add_subplot(2, 3, 4)
    ax.step(t[:-1], U[:, :4], where="post")
    b = sol.problem.bounds
    ax.axhline(b.thrust_max, color="k", ls=":")
    ax.axhline(b.thrust_min, color="k", ls=":")
    ax.set(title="rotor thrusts F_j (N)", xlabel="t (s)")
    ax.legend(["F1", "F2", "F3", "F4"])
    ax = fig.add_subplot(2, 3, 5)
    ax.step(t[:-1], U[:, 4:6], where="post")
    ax.set(title="joint torques (N m)", xlabel="t (s)")
    ax.legend(["tau1", "tau2"])
    ax = fig.add_subplot(2, 3, 6, projection="3d")
    ax.plot(p_ee[:, 0], p_ee[:, 1], p_ee[:, 2], label="end effector")
    ax.plot(q[:, 0], q[:, 1], q[:, 2], "--", label="body")
    tg = np.array([tg.position for tg in sol.problem.targets])
    ax.scatter(tg[:, 0], tg[:, 1], tg[:, 2], color="r", label="targets")
    ax.set(title="paths (m)", xlabel="X", ylabel="Y", zlabel="Z")
    ax.legend()
    fig.suptitle(f"{sol.problem.name}: {sol.solver} {sol.status}, J = {sol.cost():.5g}")
    fig.tight_layout()
    try:
        savefig(fig, path, dpi=90)
    finally:
        plt.close(fig)
    return Path(path)
