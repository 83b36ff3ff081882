"""Figure of a solution: states, controls and the end-effector path.

Depends on numpy (and matplotlib when drawing) only: :mod:`ocp.results` imports this module,
never the other way round.  ``sol`` is anything with the fields of
:class:`ocp.results.Solution` that the figure reads (``t``, ``q``, ``U``, ``ee_position()``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from qm_pin.infra.atomic import savefig
from qm_pin.model.lie import euler_zyx_deg


def plot_solution(sol: Any, path: str | Path) -> Path:
    """Save a 2x3 figure: body position, attitude, joints, thrusts, torques, EE path.

    A bare ``matplotlib.figure.Figure`` (no pyplot state) with fixed margins: half the time
    of pyplot with ``tight_layout``, which draws the figure twice."""
    from matplotlib.figure import Figure

    t, q, U = sol.t, sol.q, sol.U
    p_ee = sol.ee_position()
    fig = Figure(figsize=(13, 7))
    ax = fig.add_subplot(2, 3, 1)
    ax.plot(t, q[:, 0:3])
    ax.set(title="body position p_I (m)", xlabel="t (s)")
    ax.legend(["x", "y", "z"])
    ax = fig.add_subplot(2, 3, 2)
    ax.plot(t, euler_zyx_deg(q))
    ax.set(title="attitude ZYX (deg)", xlabel="t (s)")
    ax.legend(["roll", "pitch", "yaw"])
    ax = fig.add_subplot(2, 3, 3)
    pb = sol.problem
    n_j, n_f = pb.vehicle.n_joints, pb.actuation.n_thrusters
    ax.plot(t, np.degrees(q[:, pb.vehicle.joint_q]))
    ax.set(title="joint angles (deg)", xlabel="t (s)")
    ax.legend([f"th{i + 1}" for i in range(n_j)])
    ax = fig.add_subplot(2, 3, 4)
    ax.step(t[:-1], U[:, pb.actuation.thrust], where="post")
    lb, ub = pb.control_bounds()
    for level in sorted(set(np.r_[lb[pb.actuation.thrust], ub[pb.actuation.thrust]])):
        ax.axhline(level, color="k", ls=":")
    ax.set(title="rotor thrusts F_j (N)", xlabel="t (s)")
    ax.legend([f"F{j + 1}" for j in range(n_f)])
    ax = fig.add_subplot(2, 3, 5)
    ax.step(t[:-1], U[:, pb.actuation.torque], where="post")
    ax.set(title="joint torques (N m)", xlabel="t (s)")
    ax.legend([f"tau{i + 1}" for i in range(n_j)])
    ax = fig.add_subplot(2, 3, 6, projection="3d")
    ax.plot(p_ee[:, 0], p_ee[:, 1], p_ee[:, 2], label="end effector")
    ax.plot(q[:, 0], q[:, 1], q[:, 2], "--", label="body")
    tg = np.array([tg.position for tg in sol.problem.targets])
    ax.scatter(tg[:, 0], tg[:, 1], tg[:, 2], color="r", label="targets")
    ax.set(title="paths (m)", xlabel="X", ylabel="Y", zlabel="Z")
    ax.legend()
    fig.suptitle(f"{sol.problem.name}: {sol.solver} {sol.status}, J = {sol.cost():.5g}")
    fig.subplots_adjust(left=0.05, right=0.985, bottom=0.08, top=0.9, wspace=0.22,
                        hspace=0.35)
    savefig(fig, path, dpi=90)
    return Path(path)
